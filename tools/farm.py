"""A Flamenco render farm on this machine, for the farm tests: a manager and workers on
localhost, sharing a temporary storage folder, each worker's ``blender`` being tools/blender
with the VolRay zip installed in that worker's own Blender user folder.

    python tools/farm.py build        # builds Flamenco once (cached), prints the binaries' folder

Flamenco's source is the snapshot ../shared/farm/flamenco-src.tar.gz (its README); it is built
with Go (``go`` on PATH, else /usr/local/go/bin/go; modules from the module proxy) into
~/.cache/volray/flamenco-<hash of the tarball>/bin, once. Jobs go in through the manager's
REST API (pkg/api/flamenco-openapi.yaml).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from importlib.machinery import SourceFileLoader
from pathlib import Path
from types import ModuleType

from blender_env import cache_root

ROOT = Path(__file__).resolve().parents[1]
BLENDER = ROOT / "tools" / "blender"
SOURCE = ROOT.parent / "shared" / "farm" / "flamenco-src.tar.gz"
SOURCE_VARIABLE = "VOLRAY_FLAMENCO_SOURCE"  # another snapshot of Flamenco's source
PROGRAMS = ("flamenco-manager", "flamenco-worker")
DONE_STATES = {"completed", "failed", "canceled"}


def source_tarball() -> Path:
    return Path(os.environ.get(SOURCE_VARIABLE) or SOURCE)


def _go() -> str:
    found = shutil.which("go") or ("/usr/local/go/bin/go" if Path("/usr/local/go/bin/go").is_file() else None)
    if found is None:
        raise SystemExit("no Go toolchain: install Go (https://go.dev/dl) to build Flamenco")
    return found


def build() -> Path:
    """The folder holding flamenco-manager and flamenco-worker, built first if not cached."""
    tarball = source_tarball()
    if not tarball.is_file():
        raise SystemExit(f"{tarball}: no Flamenco source (set {SOURCE_VARIABLE})")
    digest = hashlib.sha256(tarball.read_bytes()).hexdigest()[:16]
    folder = cache_root() / f"flamenco-{digest}"
    binaries = folder / "bin"
    if all((binaries / name).is_file() for name in PROGRAMS):
        return binaries
    work = folder / "src"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    with tarfile.open(tarball) as archive:
        archive.extractall(work, filter="data")
    staging = folder / "bin-building"
    shutil.rmtree(staging, ignore_errors=True)
    print(f"building Flamenco from {tarball} into {binaries} (once)", flush=True)
    subprocess.run([_go(), "build", "-o", str(staging) + os.sep, *(f"./cmd/{name}" for name in PROGRAMS)],
                   cwd=work / "flamenco", check=True)
    shutil.rmtree(binaries, ignore_errors=True)
    staging.rename(binaries)  # whole or not at all
    shutil.rmtree(work, ignore_errors=True)
    return binaries


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def blender_environment(user: Path, line: str | None = None) -> dict[str, str]:
    """The environment of a tools/blender whose Blender user folder is ``user``."""
    environment = dict(os.environ, BLENDER_USER_RESOURCES=str(user))
    if line:
        environment["VOLRAY_BLENDER_LINE"] = line
    return environment


def install_extension(zip_path: Path, user: Path, line: str | None = None) -> None:
    """Installs and enables the zip in the Blender whose user folder is ``user``, saving its
    preferences, as a user does once per machine."""
    script = (f"import bpy; r = bpy.ops.extensions.package_install_files(filepath={str(zip_path)!r}, "
              "repo='user_default', enable_on_install=True); assert r == {'FINISHED'}, r; bpy.ops.wm.save_userpref()")
    subprocess.run([str(BLENDER), "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", script],
                   env=blender_environment(user, line), check=True, capture_output=True, text=True, timeout=300)


@dataclass
class TaskRun:
    """One task as the farm ran it: its last worker, and when it was seen active and completed
    (time.monotonic(), to the poll's half second)."""

    name: str
    job_id: str
    worker: str | None = None
    started: float | None = None
    ended: float | None = None
    status: str = ""

    @property
    def seconds(self) -> float | None:
        return None if self.started is None or self.ended is None else self.ended - self.started


@dataclass
class Worker:
    name: str
    folder: Path
    process: subprocess.Popen | None = None


@dataclass
class Farm:
    """A manager and ``workers`` workers under ``root``; ``shared`` is their shared storage."""

    root: Path
    zip_path: Path
    workers: int = 2
    line: str | None = None
    port: int = field(default_factory=free_port)
    manager: subprocess.Popen | None = None
    crew: list[Worker] = field(default_factory=list)

    @property
    def shared(self) -> Path:
        return self.root / "shared"

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> Farm:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *_exc) -> None:
        self.stop()

    def start(self) -> None:
        binaries = build()
        self.shared.mkdir(parents=True, exist_ok=True)
        manager_dir = self.root / "manager"
        manager_dir.mkdir(parents=True, exist_ok=True)
        config = {
            "_meta": {"version": 3}, "manager_name": "VolRay test farm",
            "database": str(manager_dir / "flamenco-manager.sqlite"), "listen": f"127.0.0.1:{self.port}",
            "autodiscoverable": False, "local_manager_storage_path": str(manager_dir / "storage"),
            "shared_storage_path": str(self.shared), "shaman": {"enabled": False},
            "task_timeout": "10m", "worker_timeout": "1m", "blocklist_threshold": 3,
            "task_fail_after_softfail_count": 3,
            "variables": {"blender": {"values": [{"platform": "all", "value": str(BLENDER)}]},
                          "blenderArgs": {"values": [{"platform": "all", "value": "-b -y"}]}},
        }
        (manager_dir / "flamenco-manager.yaml").write_text(json.dumps(config, indent=1))  # JSON is YAML
        self.manager = self._spawn([str(binaries / "flamenco-manager")], manager_dir, "manager")
        self._wait_for(lambda: self.get("/api/v3/version"), 120, "the manager to answer")
        for index in range(self.workers):
            folder = self.root / f"worker-{index + 1}"
            (folder / "blender-user").mkdir(parents=True, exist_ok=True)
            install_extension(self.zip_path, folder / "blender-user", self.line)
            (folder / "flamenco-worker.yaml").write_text(json.dumps({
                "manager_url": self.url + "/", "worker_name": f"volray-worker-{index + 1}",
                "task_types": ["blender", "file-management", "misc"], "restart_exit_code": 0}))
            worker = Worker(f"volray-worker-{index + 1}", folder)
            worker.process = self._spawn([str(binaries / "flamenco-worker")], folder, "worker",
                                         XDG_DATA_HOME=str(folder / "data"), XDG_CONFIG_HOME=str(folder / "config"),
                                         BLENDER_USER_RESOURCES=str(folder / "blender-user"),
                                         **({"VOLRAY_BLENDER_LINE": self.line} if self.line else {}))
            self.crew.append(worker)
        self._wait_for(lambda: len([w for w in self.get("/api/v3/worker-mgt/workers")["workers"]
                                    if w["status"] == "awake"]) == self.workers, 120, "the workers to wake up")

    def _spawn(self, command: list[str], folder: Path, log: str, **extra: str) -> subprocess.Popen:
        output = open(folder / f"{log}.log", "ab")  # noqa: SIM115 (the process keeps it)
        # a process group of its own: the worker and the Blender it runs can be killed together
        return subprocess.Popen(command, cwd=folder, stdout=output, stderr=subprocess.STDOUT,
                                env=dict(os.environ, **extra), start_new_session=True)

    def stop(self) -> None:
        for process in [w.process for w in self.crew] + [self.manager]:
            if process is not None and process.poll() is None:
                try:
                    os.killpg(process.pid, signal.SIGTERM)
                    process.wait(timeout=20)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    try:
                        os.killpg(process.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    process.wait()

    def kill_worker(self, name: str) -> None:
        """Kills the worker's whole process group (the worker and its Blender), as a machine that dies."""
        worker = next(w for w in self.crew if w.name == name)
        os.killpg(worker.process.pid, signal.SIGKILL)
        worker.process.wait()

    # the REST API
    def _request(self, method: str, path: str, body: object | None = None) -> object:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url + path, data=data, method=method,
                                         headers={"Content-Type": "application/json", "Accept": "application/json"})
        with urllib.request.urlopen(request, timeout=30) as response:
            text = response.read().decode()
        return json.loads(text) if text.strip().startswith(("{", "[")) else text

    def get(self, path: str) -> object:
        return self._request("GET", path)

    def submit_render(self, name: str, blendfile: Path, frames: str, *, chunk_size: int = 1,
                      scene: str = "Scene") -> str:
        """Submits a simple-blender-render job of ``blendfile`` (EXR frames); returns its id."""
        output = self.shared / "render" / name / "######"
        job = {"name": name, "type": "simple-blender-render", "priority": 50, "submitter_platform": "manager",
               "settings": {"frames": frames, "chunk_size": chunk_size, "render_output_root": str(self.shared / "render"),
                            "add_path_components": 0, "render_output_path": str(output),
                            "blendfile": str(blendfile), "fps": 24.0, "format": "OPEN_EXR",
                            "image_file_extension": ".exr", "has_previews": False, "scene": scene},
               "metadata": {}}
        try:
            return self._request("POST", "/api/v3/jobs", job)["id"]
        except urllib.error.HTTPError as e:
            raise RuntimeError(f"the manager refused the job: {e.read().decode()}") from None

    def output_folder(self, name: str) -> Path:
        return self.shared / "render" / name

    def job(self, job_id: str) -> dict:
        return self.get(f"/api/v3/jobs/{job_id}")

    def tasks(self, job_id: str) -> list[dict]:
        return self.get(f"/api/v3/jobs/{job_id}/tasks")["tasks"]

    def task(self, task_id: str) -> dict:
        return self.get(f"/api/v3/tasks/{task_id}")

    def task_log(self, task_id: str) -> str:
        """The task's whole log, as the manager keeps it in its storage."""
        logs = list((self.root / "manager" / "storage").rglob(f"task-{task_id}.txt"))
        if logs:
            return "\n".join(path.read_text(errors="replace") for path in logs)
        return str(self.get(f"/api/v3/tasks/{task_id}/logtail"))

    def wait_job(self, job_id: str, timeout: float) -> dict:
        """The job once it is completed, failed or canceled; TimeoutError otherwise."""
        return self._wait_for(lambda: (job := self.job(job_id))["status"] in DONE_STATES and job, timeout,
                              f"job {job_id} to end")

    def watch(self, job_ids: list[str], timeout: float, on_poll=None) -> dict[str, TaskRun]:
        """Polls the jobs until all have ended, noting when each task was first seen active
        and then completed, and on which worker; ``on_poll(tasks)`` runs at every poll."""
        runs: dict[str, TaskRun] = {}
        deadline = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            tasks = [dict(task, job_id=job_id) for job_id in job_ids for task in self.tasks(job_id)]
            for task in tasks:
                worker = (task.get("worker") or {}).get("name")
                run = runs.setdefault(task["id"], TaskRun(task["name"], job_id=task["job_id"]))
                if task["status"] == "active" and (run.started is None or run.worker != worker):
                    run.started, run.worker = now, worker
                if task["status"] == "completed" and run.ended is None:
                    run.ended, run.worker = now, worker or run.worker
                run.status = task["status"]
            if on_poll is not None:
                on_poll(tasks)
            if all(self.job(job_id)["status"] in DONE_STATES for job_id in job_ids):
                return runs
            if now > deadline:
                raise TimeoutError(f"waited {timeout:.0f} s for jobs {job_ids} to end")
            time.sleep(0.5)

    @staticmethod
    def _wait_for(check, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while True:
            try:
                result = check()
            except (urllib.error.URLError, ConnectionError, OSError):
                result = None
            if result:
                return result
            if time.monotonic() > deadline:
                raise TimeoutError(f"waited {timeout:.0f} s for {what}")
            time.sleep(0.5)


def launcher() -> ModuleType:
    """tools/blender as a module (its definitions; it runs only as a program)."""
    loader = SourceFileLoader("blender_launcher", str(BLENDER))
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader(loader.name, loader))
    loader.exec_module(module)
    return module


def line_name() -> str:
    """The Blender line tools/blender runs (VOLRAY_BLENDER_LINE, else its default)."""
    module = launcher()
    return os.environ.get(module.LINE_VARIABLE) or module.DEFAULT_LINE


def extension_zip() -> Path:
    """The zip for the line tools/blender runs, built (or refreshed) now."""
    import blender_lines
    import build_extension

    subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py")], check=True, capture_output=True)
    return build_extension.zip_path(blender_lines.line(line_name()).python)


def run_blender(*args: str, user: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    """tools/blender ``args`` with the Blender user folder ``user``, output captured."""
    return subprocess.run([str(BLENDER), *args], env=blender_environment(user), capture_output=True, text=True,
                          timeout=timeout)


def make_scene(out: Path, volumes: list[Path], user: Path, engine: str = "CYCLES", samples: int | None = None) -> None:
    """tools/farm_scene.py: the test scene of ``volumes`` saved as ``out`` (``samples``: Cycles'
    samples, else the script's)."""
    environment = dict(blender_environment(user), VOLRAY_FARM_ENGINE=engine)
    if samples is not None:
        environment["VOLRAY_FARM_SAMPLES"] = str(samples)
    made = subprocess.run([str(BLENDER), "-b", "--python-exit-code", "1", "-P", str(ROOT / "tools" / "farm_scene.py"),
                           "--", str(out), *map(str, volumes)], env=environment, capture_output=True, text=True,
                          timeout=600)
    if made.returncode != 0:
        raise RuntimeError(f"making {out} failed:\n{made.stdout[-3000:]}\n{made.stderr[-3000:]}")


def bat_command(*args: str) -> list[str]:
    """``bat ARGS`` as BAT runs itself inside Blender (its loop_via_blender), through
    tools/blender: BAT 2 runs in Blender's Python and starts further Blenders through
    bpy.app.binary_path, which tools/blender sets to itself."""
    import blender_asset_tracer

    site = Path(blender_asset_tracer.__file__).resolve().parents[1]
    return [str(BLENDER), "-q", "-b", "--factory-startup", "--python-exit-code", "47", "--python-expr",
            f"import site; site.addsitedir({str(site)!r})", "-P", str(Path(blender_asset_tracer.__file__)), "--",
            *args]


def bat_pack(blend: Path, target: Path, project: Path, user: Path) -> subprocess.CompletedProcess:
    return subprocess.run(bat_command("pack", "-p", str(project), str(blend), str(target)),
                          env=blender_environment(user), capture_output=True, text=True, timeout=600)


def read_exr(path: Path):
    """An EXR's float RGBA pixels (H, W, 4)."""
    import OpenImageIO

    buffer = OpenImageIO.ImageBuf(str(path))
    if buffer.has_error:
        raise OSError(f"{path}: {buffer.geterror()}")
    return buffer.get_pixels(OpenImageIO.FLOAT)


def write_volumes(folder: Path) -> dict[str, Path]:
    """Synthetic volumes of every file layout a packer must carry: one file (an Open SciVis
    raw name), a MetaImage header with its raw data file, a folder of DICOM slices, numbered
    TIFF slices named by a pattern."""
    import numpy as np
    import tifffile
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir(parents=True, exist_ok=True)
    z, y, x = np.mgrid[0:10, 0:12, 0:16]
    blob = (255 * np.exp(-(((x - 8) / 5) ** 2 + ((y - 6) / 4) ** 2 + ((z - 5) / 3) ** 2))).astype(np.uint8)
    one_file = folder / "blob_16x12x10_uint8.raw"
    blob.tofile(one_file)
    header = folder / "shell.mhd"
    shell = (blob > 120).astype(np.uint8) * 200 + (blob // 4)
    header.write_text("ObjectType = Image\nNDims = 3\nDimSize = 16 12 10\nElementType = MET_UCHAR\n"
                      "ElementSpacing = 1 1 1\nBinaryDataByteOrderMSB = False\nElementDataFile = shell.raw\n")
    shell.tofile(folder / "shell.raw")
    series, uid = folder / "ct", generate_uid()
    series.mkdir(exist_ok=True)
    for k in range(blob.shape[0]):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID, meta.TransferSyntaxUID = CTImageStorage, ExplicitVRLittleEndian
        meta.MediaStorageSOPInstanceUID = generate_uid()
        slice_ = Dataset()
        slice_.file_meta = meta
        slice_.SOPClassUID, slice_.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        slice_.SeriesInstanceUID, slice_.Modality, slice_.InstanceNumber = uid, "CT", k + 1
        slice_.Rows, slice_.Columns = blob.shape[1:]
        slice_.PixelSpacing, slice_.SliceThickness = [1.0, 1.0], 1.0
        slice_.ImageOrientationPatient = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        slice_.ImagePositionPatient = [0.0, 0.0, float(k)]
        slice_.SamplesPerPixel, slice_.PhotometricInterpretation = 1, "MONOCHROME2"
        slice_.BitsAllocated = slice_.BitsStored = 16
        slice_.HighBit, slice_.PixelRepresentation = 15, 0
        slice_.PixelData = (blob[k].astype("<u2") * 16).tobytes()
        slice_.save_as(series / f"IM{k:04d}.dcm", enforce_file_format=True)
    slices = folder / "slices"
    slices.mkdir(exist_ok=True)
    for k in range(blob.shape[0]):  # numbered img_1 ... img_10: natural order, not the names' order
        tifffile.imwrite(slices / f"img_{k + 1}.tif", np.ascontiguousarray(blob[k]))
    return {"one file": one_file, "header and data": header, "DICOM folder": series,
            "numbered slices": slices / "img_*.tif"}


def main(argv: list[str]) -> int:
    if argv[:1] == ["build"]:
        print(build())
        return 0
    print(__doc__)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
