"""Writes the label map of the MNI template's tissues as a Slicer-style .seg.nrrd: label 1 grey
matter where gm > wm and gm > 0.5 * 255, label 2 white matter likewise (wm > gm, wm > 0.5 * 255),
with the segments' names and colours in its Segment<N>_* fields (core.labels reads them).

    .venv/bin/python tools/make_mni_labels.py /tmp/mni_tissues.seg.nrrd
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.io import open_volume  # noqa: E402

SHARED = ROOT.parent / "shared" / "volumes"
MAPS = {name: SHARED / f"mni_icbm152_{name}_tal_nlin_sym_09a_converted.nii.gz" for name in ("t1", "gm", "wm")}
# (value, name, colour) of each segment
SEGMENTS = ((1, "grey matter", (0.95, 0.55, 0.35)), (2, "white matter", (0.35, 0.65, 1.0)))


def tissue_labels(gm: np.ndarray, wm: np.ndarray) -> np.ndarray:
    """uint8 labels: 1 where gm > wm and gm > half of 255, 2 where wm > gm likewise, else 0."""
    half = 0.5 * 255
    gm, wm = gm.astype(np.float32), wm.astype(np.float32)
    return np.where((gm > wm) & (gm > half), 1, np.where((wm > gm) & (wm > half), 2, 0)).astype(np.uint8)


def write_seg_nrrd(path: Path, labels: np.ndarray, spacing) -> None:
    """A raw NRRD of ``labels`` (nz, ny, nx) with the SEGMENTS fields."""
    nz, ny, nx = labels.shape
    fields = ["NRRD0004", "type: uint8", "dimension: 3", f"sizes: {nx} {ny} {nz}",
              f"spacings: {' '.join(f'{s:g}' for s in spacing)}", "encoding: raw"]
    for index, (value, name, colour) in enumerate(SEGMENTS):
        fields += [f"Segment{index}_Name:={name}", f"Segment{index}_LabelValue:={value}",
                   f"Segment{index}_Color:={' '.join(f'{c:g}' for c in colour)}"]
    path.write_bytes(("\n".join(fields) + "\n\n").encode("ascii") + np.ascontiguousarray(labels).tobytes())


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__)
        return 2
    missing = [str(p) for p in MAPS.values() if not p.exists()]
    if missing:
        print(f"error: the MNI maps are absent: {', '.join(missing)}", file=sys.stderr)
        return 2
    gm, wm = (open_volume(MAPS[name]) for name in ("gm", "wm"))
    write_seg_nrrd(Path(argv[0]), tissue_labels(gm.data, wm.data), gm.spacing)
    print(f"wrote {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
