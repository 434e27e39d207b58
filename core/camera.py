"""Cameras: perspective, orthographic, or raw view/projection matrices (Blender's form).

Matrices follow OpenGL: the view matrix maps world to eye space (the camera looks down -Z),
the projection maps eye space to clip space. Row 0 of every image is its top.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .errors import SettingsError
from .jsonfile import load_json

PERSPECTIVE_NEAR = 1e-3
FAR = 1e3
# eye and target, box units (the box's longest side is 1): beyond this the box would lie past
# the far plane, and float64 could not invert the view-projection matrix anyway
MAX_DISTANCE = FAR / 2
# narrower views or orthographic heights than these magnify one voxel past float precision
MIN_FOV, MAX_FOV = 1e-3, 179.0
MIN_HEIGHT = 1e-6
# an inverse of the view-projection matrix must reproduce the identity this closely
INVERSE_TOLERANCE = 1e-6


def check_invertible(matrix: np.ndarray, what: str = "camera") -> np.ndarray:
    """The inverse of a view-projection ``matrix``; SettingsError naming ``what`` when float64
    cannot invert it well enough to cast rays (singular, overflowing, or too ill-conditioned)."""
    with np.errstate(all="ignore"):  # overflow is reported below, as the user's error
        try:
            inverse = np.linalg.inv(matrix)
        except np.linalg.LinAlgError:
            inverse = None
        if (inverse is None or not np.all(np.isfinite(matrix)) or not np.all(np.isfinite(inverse))
                or not np.allclose(inverse @ matrix, np.eye(4), rtol=0.0, atol=INVERSE_TOLERANCE)):
            raise SettingsError(f"{what}: the view-projection matrix cannot be inverted (singular, "
                                "or too far from the box for double precision)")
    return inverse


def _check_distance(point: np.ndarray, key: str) -> None:
    with np.errstate(over="ignore"):  # 1e300 overflows to inf: too far, as it should read
        distance = float(np.linalg.norm(point))
    if not distance <= MAX_DISTANCE:
        raise SettingsError(f"camera: {key} lies {distance:.3g} box units from the origin; at most "
                            f"{MAX_DISTANCE:g} (the far plane is at {FAR:g}, the box's longest side is 1)")


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    for key, point in (("eye", eye), ("target", target)):
        _check_distance(point, key)
    if not (up.shape == (3,) and np.all(np.isfinite(up))):
        raise SettingsError(f"camera: up must be three finite numbers, got {up.tolist()}")
    up = up / max(float(np.max(np.abs(up))), 1e-300)  # only its direction matters; no overflow
    f = target - eye
    if np.linalg.norm(f) < 1e-12:
        raise SettingsError("camera: eye and target coincide")
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    if np.linalg.norm(s) < 1e-9 * max(np.linalg.norm(up), 1e-30):
        raise SettingsError("camera: up is parallel to the view direction (or zero)")
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def perspective(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / np.tan(np.radians(fov_y) / 2.0)
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1] = f / aspect, f
    p[2, 2], p[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
    p[3, 2] = -1.0
    return p


def orthographic(height: float, aspect: float, near: float, far: float) -> np.ndarray:
    p = np.eye(4)
    p[0, 0], p[1, 1] = 2.0 / (height * aspect), 2.0 / height
    p[2, 2], p[2, 3] = -2.0 / (far - near), -(far + near) / (far - near)
    return p


def _vec3(d: dict, key: str, name: str) -> np.ndarray:
    try:
        v = np.array(d[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise SettingsError(f"{name}: {key!r} must be three numbers") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SettingsError(f"{name}: {key!r} must be three finite numbers, got {d.get(key)!r}")
    return v


def _matrix(d: dict, key: str, name: str) -> np.ndarray:
    try:
        m = np.array(d[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise SettingsError(f"{name}: {key!r} must be a 4x4 matrix (list of 4 rows)") from None
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise SettingsError(f"{name}: {key!r} must be a finite 4x4 matrix (list of 4 rows)")
    return m


@dataclass
class Camera:
    """A camera; ``projection(aspect)`` gives the projection for an image of aspect W / H."""

    view: np.ndarray
    kind: str = "perspective"
    fov_y: float = 30.0
    height: float = 1.0
    fixed_projection: np.ndarray | None = None
    eye: np.ndarray | None = None
    target: np.ndarray | None = None
    up: np.ndarray | None = None

    def __post_init__(self) -> None:
        with np.errstate(all="ignore"):
            matrix = self.projection(1.0) @ self.view
        check_invertible(matrix)

    @classmethod
    def perspective(cls, eye, target, up=(0.0, 0.0, 1.0), fov_y: float = 30.0) -> Camera:
        if not (MIN_FOV <= float(fov_y) <= MAX_FOV):
            raise SettingsError(f"camera: fov_y must lie in [{MIN_FOV:g}, {MAX_FOV:g}] degrees, got {fov_y}")
        return cls(look_at(eye, target, up), "perspective", fov_y=float(fov_y),
                   eye=np.asarray(eye, float), target=np.asarray(target, float), up=np.asarray(up, float))

    @classmethod
    def orthographic(cls, eye, target, up=(0.0, 0.0, 1.0), height: float = 1.0) -> Camera:
        if not (np.isfinite(height) and MIN_HEIGHT <= float(height) <= FAR):
            raise SettingsError(f"camera: orthographic height must lie in [{MIN_HEIGHT:g}, {FAR:g}] box "
                                f"units, got {height}")
        return cls(look_at(eye, target, up), "orthographic", height=float(height),
                   eye=np.asarray(eye, float), target=np.asarray(target, float), up=np.asarray(up, float))

    @classmethod
    def from_matrices(cls, view, projection) -> Camera:
        view, projection = np.asarray(view, np.float64), np.asarray(projection, np.float64)
        if view.shape != (4, 4) or projection.shape != (4, 4):
            raise SettingsError("camera: view and projection must be 4x4 matrices")
        return cls(view, "matrices", fixed_projection=projection)

    def projection(self, aspect: float) -> np.ndarray:
        if self.fixed_projection is not None:
            return self.fixed_projection
        if self.kind == "orthographic":
            return orthographic(self.height, aspect, 0.0, FAR)
        return perspective(self.fov_y, aspect, PERSPECTIVE_NEAR, FAR)

    def inverse_view_projection(self, width: int, height: int) -> np.ndarray:
        return np.linalg.inv(self.projection(width / height) @ self.view)

    def ray_coefficients(self, width: int, height: int) -> dict[str, np.ndarray]:
        """Rays as functions of NDC (x, y), linear in x and y, from float64 maths.

        The near-plane point is N = near_x x + near_y y + near_0 (homogeneous) and the clip-space
        z axis maps to ``delta``, so the direction N.w delta.xyz - delta.w N.xyz is linear too:
        dir_x x + dir_y y + dir_0. Unprojecting two points in float32 instead loses the
        direction to cancellation when far / near is large (as in Blender's viewports).
        """
        inv = self.inverse_view_projection(width, height)
        near = {"near_x": inv[:, 0], "near_y": inv[:, 1], "near_0": inv[:, 3] - inv[:, 2]}
        delta = inv[:, 2]

        def direction(n: np.ndarray) -> np.ndarray:
            return n[3] * delta[:3] - delta[3] * n[:3]

        return {**near, "delta": delta, "dir_x": direction(near["near_x"]),
                "dir_y": direction(near["near_y"]), "dir_0": direction(near["near_0"])}

    def pixel_rays(self, width: int, height: int, offset: tuple[float, float] = (0.0, 0.0)):
        """Ray origins on the near plane and unit directions through pixel centres (+ offset in
        pixels), shape (height, width, 3) each, row 0 at the top: the shader's rays."""
        c = self.ray_coefficients(width, height)
        x = (2.0 * (np.arange(width) + 0.5 + offset[0]) / width) - 1.0
        y = 1.0 - (2.0 * (np.arange(height) + 0.5 - offset[1]) / height)
        nx, ny = (v[..., None] for v in np.meshgrid(x, y))
        near = nx * c["near_x"] + ny * c["near_y"] + c["near_0"]
        direction = nx * c["dir_x"] + ny * c["dir_y"] + c["dir_0"]
        return near[..., :3] / near[..., 3:4], direction / np.linalg.norm(direction, axis=-1, keepdims=True)

    # -- files -----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        if self.kind == "matrices":
            return {"view": self.view.tolist(), "projection": self.fixed_projection.tolist()}
        d = {"type": self.kind, "eye": self.eye.tolist(), "target": self.target.tolist(),
             "up": self.up.tolist()}
        d.update({"fov_y": self.fov_y} if self.kind == "perspective" else {"height": self.height})
        return d

    @classmethod
    def from_dict(cls, d: object, name: str = "camera") -> Camera:
        if not isinstance(d, dict):
            raise SettingsError(f"{name}: expected a JSON object")
        try:
            return cls._from_dict(d, name)
        except SettingsError as e:
            raise SettingsError(f"{name}: {str(e).removeprefix(name + ': ').removeprefix('camera: ')}") from None

    @classmethod
    def _from_dict(cls, d: dict, name: str) -> Camera:
        if "view" in d or "projection" in d:
            return cls.from_matrices(_matrix(d, "view", name), _matrix(d, "projection", name))
        kind = d.get("type", "perspective")
        eye, target = _vec3(d, "eye", name), _vec3(d, "target", name)
        up = _vec3(d, "up", name) if "up" in d else np.array([0.0, 0.0, 1.0])
        if kind not in ("perspective", "orthographic"):
            raise SettingsError(f"{name}: type must be 'perspective' or 'orthographic', got {kind!r}")
        key, default = ("fov_y", 30.0) if kind == "perspective" else ("height", 1.0)
        try:
            value = float(d.get(key, default))
        except (TypeError, ValueError, OverflowError):
            raise SettingsError(f"{name}: {key} must be a number, got {d.get(key)!r}") from None
        make = cls.perspective if kind == "perspective" else cls.orthographic
        return make(eye, target, up, value)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Camera:
        return cls.from_dict(load_json(path, "camera"), name=str(path))


def default_camera(extent: np.ndarray, fov_y: float = 30.0) -> Camera:
    """A three-quarter view from above that frames the whole box with a small margin."""
    extent = np.asarray(extent, np.float64)
    centre = extent / 2.0
    direction = np.array([0.5, -1.0, 0.85])
    direction /= np.linalg.norm(direction)
    radius = np.linalg.norm(extent) / 2.0
    distance = radius / np.sin(np.radians(fov_y) / 2.0) * 1.02
    return Camera.perspective(centre + direction * distance, centre, (0.0, 0.0, 1.0), fov_y)
