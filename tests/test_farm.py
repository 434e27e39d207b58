"""VolRay on a real Flamenco farm (opt-in: slow, it builds Flamenco and runs a farm):

    .venv/bin/python -m pytest -m farm -s tests/test_farm.py               # about 2 minutes here
    .venv/bin/python -m pytest -m farm_lost_worker -s tests/test_farm.py   # about 6 minutes more

Flamenco is built once (tools/farm.py, cached in ~/.cache/volray); a manager and two workers
run on localhost with a temporary shared storage, each worker's ``blender`` is tools/blender
(a bpy-only Blender line) with the extension zip installed in that worker's own Blender user
folder. The .blend on the shared storage has a VolRay volume at a relative path (a MetaImage
header and its data file), a cube in front, a moving camera, Cycles with the volumes composited
in (tools/farm_scene.py); its BAT-packed copy is a second job. Every frame of both equals a
local render of the same .blend (RGBA RMSE < 1e-3). A copy without its data file fails its
tasks, naming the file in the task log, and the job ends failed. With ``-s`` the test prints
each task's worker and time.

The lost-worker test kills one worker's process group (the worker and its Blender) in the
middle of a task: the manager requeues the task once it sees the worker gone, which its
timeout checker first looks at 5 minutes after the manager starts (hard-coded), and the other
worker finishes the job.
"""

import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import farm  # noqa: E402

FRAMES = "1-6"
FRAME_NUMBERS = range(1, 7)
TOLERANCE = 1e-3  # RGBA RMSE
JOB_SECONDS = 1500  # two workers on a shared 2-core machine; each task starts a Blender
LOST_WORKER_SAMPLES = 2048  # Cycles samples of the lost-worker scene's frames


HIDE_VOLUMES = "import bpy\nfor o in bpy.data.objects:\n    o.hide_render = o.hide_render or o.volray.is_volume"


def _local_frames(blend: Path, out: Path, user: Path) -> dict:
    """The frames of ``blend`` rendered here, in one tools/blender process."""
    started = time.monotonic()
    local = farm.run_blender("-b", "-y", str(blend), "-o", str(out / "######"), "-F", "OPEN_EXR", "-f", "1..6",
                             user=user)
    assert local.returncode == 0, local.stdout[-3000:] + local.stderr[-3000:]
    print(f"\nlocal render of {blend.name}: {(time.monotonic() - started) / 6:.1f} s per frame (one process)")
    return {n: farm.read_exr(out / f"{n:06d}.exr") for n in FRAME_NUMBERS}


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """(root, user, scene.blend on the shared storage, its data file, the local frames)."""
    root = tmp_path_factory.mktemp("farm")
    shared = root / "farm" / "shared"
    user = root / "local-blender-user"
    farm.install_extension(farm.extension_zip(), user)
    volumes = farm.write_volumes(shared / "project" / "data")
    blend = shared / "project" / "scene.blend"
    farm.make_scene(blend, [volumes["header and data"]], user)
    frames = _local_frames(blend, root / "local", user)
    assert all(frame[..., 3].min() > 0.99 for frame in frames.values())  # an opaque film
    assert np.abs(frames[1] - frames[6]).max() > 0.05  # the camera moves
    hidden = farm.run_blender("-b", str(blend), "--python-expr", HIDE_VOLUMES, "-o", str(root / "hidden" / "#"),
                              "-F", "OPEN_EXR", "-f", "1", user=user)
    assert hidden.returncode == 0, hidden.stdout[-3000:] + hidden.stderr[-3000:]
    assert np.abs(farm.read_exr(root / "hidden" / "1.exr") - frames[1]).max() > 0.1  # the volume is in the frames
    return root, user, blend, volumes["header and data"], frames


def _check_frames(output: Path, local: dict) -> list[float]:
    errors = []
    for number, expected in local.items():
        path = output / f"{number:06d}.exr"
        assert path.is_file(), f"{path} was not rendered: {sorted(p.name for p in output.glob('*'))}"
        errors.append(float(np.sqrt(np.mean((farm.read_exr(path) - expected) ** 2))))
    assert max(errors) < TOLERANCE, errors
    return errors


def _report(runs: dict[str, farm.TaskRun], names: dict[str, str]) -> None:
    print()
    for run in sorted(runs.values(), key=lambda r: (names[r.job_id], r.name)):
        seconds = f"{run.seconds:5.1f} s" if run.seconds is not None else "   -   "
        print(f"  {names[run.job_id]:8} {run.name:10} {run.status:10} {run.worker or '-':16} {seconds}")
    by_worker: dict[str, list[float]] = {}
    for run in runs.values():
        if run.seconds is not None:
            by_worker.setdefault(run.worker, []).append(run.seconds)
    for worker, seconds in sorted(by_worker.items()):
        print(f"  {worker}: {len(seconds)} tasks, {np.mean(seconds):.1f} s per task (wall time seen by the "
              f"manager's API, {min(seconds):.1f} to {max(seconds):.1f})")


def survivor_line(runs: dict[str, farm.TaskRun], task_id: str) -> str:
    run = runs[task_id]
    return f"it was finished by {run.worker} ({run.seconds:.1f} s after it started again)"


@pytest.mark.farm
def test_shared_storage_packed_and_missing_file_jobs(project):
    root, user, blend, data_file, local = project
    shared = blend.parents[1]
    packed = farm.bat_pack(blend, shared / "packed", blend.parent, user)
    assert packed.returncode == 0, packed.stdout[-3000:] + packed.stderr[-3000:]
    assert (shared / "packed" / "data" / "shell.raw").is_file()
    missing = shared / "missing" / "scene.blend"
    missing.parent.mkdir()
    shutil.copy(blend, missing)  # its //data/shell.mhd is not beside it
    with farm.Farm(root / "farm", farm.extension_zip()) as running:
        jobs = {"shared": running.submit_render("shared", blend, FRAMES),
                "packed": running.submit_render("packed", shared / "packed" / "scene.blend", FRAMES),
                "missing": running.submit_render("missing", missing, FRAMES)}
        runs = running.watch(list(jobs.values()), JOB_SECONDS)
        _report(runs, {job_id: name for name, job_id in jobs.items()})
        statuses = {name: running.job(job_id)["status"] for name, job_id in jobs.items()}
        failed = [t for t in running.tasks(jobs["missing"]) if t["status"] == "failed"]
        logs = "\n".join(running.task_log(t["id"]) for t in failed)
    assert statuses == {"shared": "completed", "packed": "completed", "missing": "failed"}, statuses
    print("RMSE shared:", _check_frames(running.output_folder("shared"), local))
    print("RMSE packed:", _check_frames(running.output_folder("packed"), local))
    assert failed, "no task of the missing-file job failed"
    assert str(missing.parent / "data" / "shell.mhd") in logs, logs[-3000:]
    print("the failed task's log says:", *[line for line in logs.splitlines() if "shell.mhd" in line], sep="\n  ")
    assert not list(running.output_folder("missing").glob("*.exr"))  # no frame without its volume


@pytest.mark.farm_lost_worker
def test_a_lost_workers_task_is_requeued_and_finished_by_the_other(project):
    root, user, blend, data_file, _local = project
    slow = blend.with_name("slow.blend")  # frames of a few seconds: a task is still running when killed
    farm.make_scene(slow, [data_file], user, samples=LOST_WORKER_SAMPLES)
    local = _local_frames(slow, root / "local-slow", user)
    killed: list[tuple[str, str]] = []

    with farm.Farm(root / "farm-lost", farm.extension_zip()) as running:
        job = running.submit_render("lost", slow, FRAMES, chunk_size=3)

        def kill_mid_task(tasks: list[dict]) -> None:
            if killed:
                return
            for task in tasks:
                worker = (task.get("worker") or {}).get("name")
                if task["status"] == "active" and worker and 1 <= task["steps_completed"] < task["steps_total"]:
                    running.kill_worker(worker)  # one frame written, two to go
                    killed.append((task["id"], worker))
                    return

        runs = running.watch([job], JOB_SECONDS, on_poll=kill_mid_task)
        _report(runs, {job: "lost"})
        status = running.job(job)["status"]
        task_id, lost = killed[0] if killed else (None, None)
        final = running.task(task_id) if task_id else {}
        log = running.task_log(task_id) if task_id else ""
    print(f"killed {lost} in the middle of {runs[task_id].name}; {survivor_line(runs, task_id)}" if killed else "")
    assert killed, "no task was seen active with a frame done"
    assert status == "completed", status
    survivor = final["worker"]["name"]
    assert survivor != lost, (lost, survivor)
    assert "because worker timed out" in log, log[-3000:]  # the manager's requeue, in the task log
    _check_frames(running.output_folder("lost"), local)
