"""What a sample of the ray caster costs: the composed source of a variant holds no division on
the march's per-sample path, no coherence bookkeeping where coherence is off and no skipping
code where skipping is off (read from the preprocessed text of its functions); and the builds
with those forms back (core/bench/breakdown.py's OTHER_FORMS, the bench's ablations) give the
same image within 1e-5."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scenes import perspective_oblique, settings, smooth_tf, sphere

from core.bench.instrumentation import instrumented
from core.gpu.variants import variant_defines
from core.request import make_request
from core.shaders import COHERENCE, EMPTY_SKIPPING, compose, raycast_defines

_DIRECTIVE = re.compile(r"^\s*#\s*(ifdef|ifndef|if|elif|else|endif|define)\b\s*(.*)$")
_COMMENT = re.compile(r"//[^\n]*")
# the functions every full step of a march runs (the runs' loops down to the fetch and the
# table read; the peeled first and last segment may divide: partial_step's fraction)
PER_SAMPLE = ("march_run", "march_base_run", "walk_to", "walk_to_point", "walked_segment", "composite_segment",
              "classify", "scalar", "stored_value", "transfer", "segment")
# what empty skipping computes at every brick face a ray meets
PER_BRICK = ("brick_texel", "slab_inverse", "slab_range")


def _condition(text: str, defined: set[str]) -> bool:
    expression = re.sub(r"defined\s*\(\s*(\w+)\s*\)", lambda m: str(m.group(1) in defined), text)
    expression = expression.replace("&&", " and ").replace("||", " or ")
    return bool(eval(re.sub(r"!(?!=)", " not ", expression)))  # the shaders' own #if lines only


def preprocessed(text: str) -> tuple[str, dict[str, str]]:
    """``text`` with its #if branches resolved (the #defines it makes and its header's) and the
    function-like and object macros it defines, by name (their bodies, comments dropped)."""
    defined: set[str] = set()
    macros: dict[str, str] = {}
    stack: list[tuple[bool, bool]] = []  # (this branch is live, a branch of this #if was taken)
    out = []
    for line in text.splitlines():
        match = _DIRECTIVE.match(line)
        live = all(state for state, _ in stack)
        if match is None:
            if live:
                out.append(line)
            continue
        kind, rest = match.group(1), _COMMENT.sub("", match.group(2)).strip()
        if kind in ("ifdef", "ifndef", "if"):
            outer = live
            taken = outer and (rest in defined if kind == "ifdef" else rest not in defined if kind == "ifndef"
                               else _condition(rest, defined))
            stack.append((taken, taken))
        elif kind == "elif":
            _, was_taken = stack.pop()
            outer = all(state for state, _ in stack)
            taken = outer and not was_taken and _condition(rest, defined)
            stack.append((taken, was_taken or taken))
        elif kind == "else":
            _, was_taken = stack.pop()
            outer = all(state for state, _ in stack)
            stack.append((outer and not was_taken, True))
        elif kind == "endif":
            stack.pop()
        elif live:  # define
            name = re.match(r"(\w+)", rest).group(1)
            defined.add(name)
            macros[name] = rest[len(name):].strip()
    return "\n".join(out), macros


def body(text: str, name: str) -> str:
    """The body of every function ``name`` (overloads together) in preprocessed ``text``."""
    bodies = []
    for match in re.finditer(rf"^\w+\s+{name}\s*\([^;{{]*\)\s*\{{", text, re.MULTILINE):
        depth, end = 1, match.end()
        while depth:
            depth += {"{": 1, "}": -1}.get(text[end], 0)
            end += 1
        bodies.append(text[match.end():end - 1])
    assert bodies, f"no function {name}"
    return _COMMENT.sub("", "\n".join(bodies))


def expanded(code: str, macros: dict[str, str]) -> str:
    """``code`` with each macro's name replaced by its body (one level: enough for these)."""
    for name, definition in macros.items():
        code = re.sub(rf"\b{name}\b", f" {definition} ", code)
    return code


def fragment(**kw) -> tuple[str, dict[str, str]]:
    defines = variant_defines(raycast_defines(settings(**kw)), None, "linear")
    return preprocessed(compose("raycast", "fragment", defines).text)


@pytest.mark.parametrize("classification", ["post", "preint"])
def test_no_division_per_sample(classification):
    """(preint-approx's segment is a quotient of its integrals: it divides by its model.)"""
    text, macros = fragment(classification=classification)
    for name in PER_SAMPLE:
        code = expanded(body(text, name), macros)
        code = re.sub(r"partial_step\([^;]*\)", "", code)  # a partial segment's fraction
        assert "/" not in code, f"{classification}: {name}() divides: {code}"
    for name in PER_BRICK:
        assert "/" not in expanded(body(text, name), macros), f"{name}() divides"


def test_the_previous_forms_divide():
    """The check above can fail: the bench's PER_SAMPLE_DIVISIONS build divides in scalar()
    and transfer() again."""
    defines = (*variant_defines(raycast_defines(settings()), None, "linear"), "PER_SAMPLE_DIVISIONS")
    text, macros = preprocessed(compose("raycast", "fragment", defines).text)
    assert "/" in expanded(body(text, "stored_value"), macros)
    assert "/" in expanded(body(text, "brick_texel"), macros)
    assert "table_coord(s, u_tf_size)" in expanded(body(text, "transfer"), macros).replace(" u_tf_size ", "u_tf_size")


def test_coherence_bookkeeping_only_with_coherence():
    assert COHERENCE not in raycast_defines(settings(coherence=False, rays=4))
    assert COHERENCE not in raycast_defines(settings(coherence=True, rays=1))
    off, _ = fragment(coherence=False, rays=4)
    on, _ = fragment(coherence=True, rays=4)
    assert "hit =" not in body(off, "classify")
    assert "hit =" in body(on, "classify")
    assert "bool coherent = false" in body(off, "main")


def test_skipping_code_only_with_skipping():
    """Without skipping, the skipping's set-up is behind a constant false (compiled out)."""
    assert EMPTY_SKIPPING in raycast_defines(settings(empty_skipping=True))
    assert EMPTY_SKIPPING not in raycast_defines(settings(empty_skipping=False))
    for skipping in (False, True):
        text, macros = fragment(empty_skipping=skipping)
        switch = "u_skip_empty" if skipping else "false"
        assert re.search(rf"if \(!\s*{switch}\s*\) return RUN_ON;", expanded(body(text, "plan_run"), macros))
        assert re.search(rf"bool free_jump =\s*{switch}\s*&&", expanded(body(text, "march"), macros))


@pytest.mark.parametrize("kw", [dict(classification="preint", rays=3, coherence=False),
                                dict(classification="post", rays=1, empty_skipping=False),
                                dict(classification="preint-approx", rays=2, coherence=False, empty_skipping=False)])
def test_previous_forms_give_the_same_image(gl, kw):
    """The shipped build against the builds with the forms it leaves out back in, each a
    bench ablation: the per-sample divisions, the coherence bookkeeping with coherence off and
    the skipping code with skipping off."""
    request = make_request(sphere(), smooth_tf(), perspective_oblique(), settings(samples=96, **kw))
    fbo = gl.target((32, 32))
    images = {}
    for form in ((), ("PER_SAMPLE_DIVISIONS",), (COHERENCE,), (EMPTY_SKIPPING,)):
        gl.draw_request(fbo, request, instrumentation=instrumented(*form))
        images[form] = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).copy()
    shipped = images.pop(())
    assert shipped.max() > 0.05  # the sphere is in the picture
    for form, image in images.items():
        assert np.abs(image - shipped).max() <= 1e-5, form
