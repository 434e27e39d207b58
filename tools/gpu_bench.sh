#!/usr/bin/env bash
# The real-GPU run of the benchmarks (issue 13): the paper's Table 1 at 512 x 512, the fetch
# ceiling and the side-by-side VTK comparison, headless on EGL, in a few minutes.
#
#   bash tools/gpu_bench.sh prepare   # here, with network: wheels and volumes into .gpu_bench/
#   bash tools/gpu_bench.sh run OUT   # on the GPU machine (no network): writes OUT/BENCHMARKS.md
#
# The device machine has no network and no ../shared: `prepare` downloads the wheels the bench
# needs for its Python and copies the two shared volumes into .gpu_bench/ (git-ignored via
# .git/info/exclude), which the device tool carries; `run` installs them offline and runs.
set -euo pipefail
cd "$(dirname "$0")/.."
stage=.gpu_bench
python=${PYTHON:-python3}

case "${1:-}" in
prepare)
    mkdir -p "$stage/wheels" "$stage/volumes"
    grep -qx "/$stage/" .git/info/exclude 2>/dev/null || echo "/$stage/" >> .git/info/exclude
    version=${GPU_PYTHON_VERSION:-3.12}
    for platform in manylinux_2_28_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64; do
        platforms+=(--platform "$platform")
    done
    # the runtime and the bench extras, with their dependencies, for the device's Python
    "$python" -m pip download -q --only-binary=:all: --python-version "$version" --implementation cp \
        "${platforms[@]}" -d "$stage/wheels" numpy moderngl glcontext pynrrd matplotlib tqdm "vtk>=9.4"
    cp ../shared/volumes/Bucky.pvm ../shared/volumes/Daisy.pvm "$stage/volumes/" 2>/dev/null ||
        echo "warning: ../shared/volumes absent: Bucky and Daisy will be synthetic stand-ins" >&2
    du -sh "$stage"
    ;;
run)
    out=${2:?usage: tools/gpu_bench.sh run OUT_DIR}
    site=$(mktemp -d)
    "$python" -m pip install -q --no-index --no-deps --no-compile --target "$site" "$stage"/wheels/*.whl
    export PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" VOLRAY_SHARED_VOLUMES="$PWD/$stage/volumes"
    # NVIDIA's EGL vendor file where the driver provides one (a container without glvnd config)
    for vendor in /usr/share/glvnd/egl_vendor.d/10_nvidia.json \
                  /usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json; do
        [ -f "$vendor" ] && export __EGL_VENDOR_LIBRARY_FILENAMES="$vendor" && break
    done
    command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
    mkdir -p "$out"
    "$python" -m core bench --quick --paper-size --sections table1,ceiling,peer --no-progress --out-dir "$out"
    ;;
*)
    echo "usage: bash tools/gpu_bench.sh prepare | run OUT_DIR" >&2
    exit 2
    ;;
esac
