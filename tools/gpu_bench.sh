#!/usr/bin/env bash
# The real-GPU run of the benchmarks (issue 13): the paper's Table 1 at 512 x 512, the fetch
# ceiling, the VTK peer, issue 13's side-by-side with VTK and the ceiling (versus, at the issue's
# 256 x 256) and the breakdown of a frame, headless on EGL, in a few minutes.
#
#   bash tools/gpu_bench.sh prepare   # here, with network: wheels and volumes into .gpu_bench/
#   bash tools/gpu_bench.sh run OUT   # on the GPU machine (no network): writes OUT/BENCHMARKS.md
#
# The device machine has no network and no ../shared: `prepare` downloads the wheels the bench
# needs for its Python and copies the two shared volumes into .gpu_bench/ (git-ignored via
# the repository's info/exclude), which the device tool carries; `run` installs them offline and
# runs. SHARED_VOLUMES names the folder `prepare` copies from (default: ../shared/volumes).
# VTK's wheel (over 100 MB) goes to .gpu_bench/vtk apart from the rest: where the carry is
# limited (the device tool carries 64 MiB), carry .gpu_bench/wheels and .gpu_bench/volumes only;
# `run` installs VTK where it is there, else the peer and versus sections say VTK is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
stage=.gpu_bench
python=${PYTHON:-python3}

case "${1:-}" in
prepare)
    mkdir -p "$stage/wheels" "$stage/vtk" "$stage/volumes"
    exclude="$(git rev-parse --git-common-dir)/info/exclude"  # a worktree's .git is a file
    mkdir -p "$(dirname "$exclude")"
    grep -qx "/$stage/" "$exclude" 2>/dev/null || echo "/$stage/" >> "$exclude"
    version=${GPU_PYTHON_VERSION:-3.12}
    for platform in manylinux_2_28_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64; do
        platforms+=(--platform "$platform")
    done
    # the runtime and the bench extras, with their dependencies, for the device's Python
    download=("$python" -m pip download -q --only-binary=:all: --python-version "$version" --implementation cp
              "${platforms[@]}")
    "${download[@]}" -d "$stage/wheels" numpy moderngl glcontext pynrrd matplotlib tqdm
    "${download[@]}" -d "$stage/vtk" --no-deps "vtk>=9.4"  # its dependencies are among the above
    shared=${SHARED_VOLUMES:-../shared/volumes}
    cp "$shared/Bucky.pvm" "$shared/Daisy.pvm" "$stage/volumes/" 2>/dev/null ||
        echo "warning: $shared lacks Bucky.pvm / Daisy.pvm: the sections that need them will skip them" >&2
    du -sh "$stage"
    ;;
run)
    out=${2:?usage: tools/gpu_bench.sh run OUT_DIR}
    site=$(mktemp -d)
    [ -d "$stage/wheels" ] || { echo "error: no $stage/wheels: run 'bash tools/gpu_bench.sh prepare' first" >&2; exit 2; }
    wheels=("$stage"/wheels/*.whl)
    compgen -G "$stage/vtk/*.whl" >/dev/null && wheels+=("$stage"/vtk/*.whl)
    "$python" -m pip install -q --no-index --no-deps --no-compile --target "$site" "${wheels[@]}"
    export PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" VOLRAY_SHARED_VOLUMES="$PWD/$stage/volumes"
    # NVIDIA's EGL vendor file where the driver provides one (a container without glvnd config)
    for vendor in /usr/share/glvnd/egl_vendor.d/10_nvidia.json \
                  /usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json; do
        [ -f "$vendor" ] && export __EGL_VENDOR_LIBRARY_FILENAMES="$vendor" && break
    done
    command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
    mkdir -p "$out"
    "$python" -m core bench --quick --paper-size --sections table1,ceiling,peer,versus,breakdown --no-progress \
        --out-dir "$out"
    ;;
*)
    echo "usage: bash tools/gpu_bench.sh prepare | run OUT_DIR" >&2
    exit 2
    ;;
esac
