#!/usr/bin/env bash
# Installs whatever dcdc needs that is missing on a Debian machine (Debian
# packages, Python packages) and builds and installs the dcdc package.
# Idempotent: a second run with unchanged sources installs and builds nothing.
#
#   scripts/setup.sh            # dcdc package only
#   DCDC_SETUP_TESTS=1 scripts/setup.sh   # also the test tools (pytest, MAVSDK, Chromium)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

PYTHON=${PYTHON:-python3}
APT_PACKAGES=(g++ libeigen3-dev libceres-dev libgtest-dev)
if [ "${DCDC_SETUP_TESTS:-0}" = 1 ]; then
  APT_PACKAGES+=(chromium)  # tests/test_report.py loads the HTML report in headless chromium
fi

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

py_missing=()
need_module() { "$PYTHON" -c "import $1" 2>/dev/null || py_missing+=("$2"); }
need_module numpy "numpy>=1.24"
need_module scipy "scipy>=1.10"
need_module matplotlib "matplotlib>=3.6"
need_module scikit_build_core "scikit-build-core>=0.10"
need_module pybind11 "pybind11>=2.12"
need_module pymavlink "pymavlink>=2.4.40"
need_module distributed "dask[distributed]>=2024.1"  # dcdc campaign
need_module pyulog "pyulog>=1.0"  # dcdc calibrate (PX4 ULog)
command -v cmake >/dev/null || py_missing+=("cmake>=3.18")
command -v ninja >/dev/null || py_missing+=("ninja")
if [ "${DCDC_SETUP_TESTS:-0}" = 1 ]; then
  need_module pytest "pytest>=7"
  need_module hypothesis "hypothesis>=6"
  need_module xdist "pytest-xdist>=3"
  # Interop test of the MAVLink harness with a real MAVSDK client (the 4.x
  # native binding). Best effort: the test skips when it is missing. (MAVProxy
  # has a test too, but it pulls in opencv and vtk: install it by hand.)
  interop_missing=()
  "$PYTHON" -c "import mavsdk.asyncio" 2>/dev/null || interop_missing+=("mavsdk>=4,<5")
fi
if [ ${#py_missing[@]} -gt 0 ]; then
  echo "setup: installing Python packages: ${py_missing[*]}"
  "$PYTHON" -m pip install -q --root-user-action=ignore "${py_missing[@]}"
fi
if [ "${interop_missing[*]:-}" != "" ]; then
  echo "setup: installing interop test clients: ${interop_missing[*]}"
  "$PYTHON" -m pip install -q --root-user-action=ignore "${interop_missing[@]}" \
    || echo "setup: warning: could not install ${interop_missing[*]}; their tests will skip" >&2
fi

# Rebuild the package only when a source changed since the last install: the
# installed package carries the hash of the sources it was built from.
stamp=$(cat pyproject.toml CMakeLists.txt $(git ls-files -co --exclude-standard cpp python sitl 2>/dev/null || find cpp python sitl -type f) 2>/dev/null | sha256sum | cut -d' ' -f1)
installed_stamp() {
  "$PYTHON" - <<'PY' 2>/dev/null
import pathlib, dcdc
print((pathlib.Path(dcdc.__file__).parent / ".source-stamp").read_text().strip())
PY
}
# With DCDC_SETUP_TESTS=1 the same build also compiles the GoogleTest suite
# (ctest runs it from build-py/, scripts/test.sh), so the core is compiled
# once; a build with tests serves a setup without them too.
build_args=()
want="$stamp"
if [ "${DCDC_SETUP_TESTS:-0}" = 1 ]; then
  build_args=(-C cmake.define.DCDC_BUILD_TESTS=ON)
  want="$stamp+tests"
fi
have=$(installed_stamp || true)
if [ "$have" = "$want" ] || [ "$have" = "$stamp+tests" ]; then
  echo "setup: dcdc is up to date"
else
  echo "setup: building and installing dcdc (C++ core + Python bindings${build_args:+ + C++ tests})..."
  "$PYTHON" -m pip install -q --root-user-action=ignore --no-build-isolation --no-deps "${build_args[@]}" .
  "$PYTHON" - "$want" <<'PY'
import pathlib, sys, dcdc
(pathlib.Path(dcdc.__file__).parent / ".source-stamp").write_text(sys.argv[1] + "\n")
PY
fi

# The commands dcdc installs (dcdc, dcdc-sitl, dcdc-mavlink) sit beside the
# interpreter that installed them. That folder is on PATH for an activated
# venv or the system Python, but not for pyenv (whose shims must be rehashed)
# nor for a venv or an interpreter called by its path. Make them reachable, or
# say plainly where they are; `python3 -m dcdc` works whatever PATH is.
scripts_dir=$("$PYTHON" -c 'import sysconfig; print(sysconfig.get_path("scripts"))')
unreachable=()
for cmd in dcdc dcdc-sitl dcdc-mavlink; do
  [ -x "$scripts_dir/$cmd" ] || continue
  found=$(command -v "$cmd" 2>/dev/null || true)
  if [ -z "$found" ] && command -v pyenv >/dev/null && [ "${scripts_dir#"$(pyenv root)"/}" != "$scripts_dir" ]; then
    pyenv rehash 2>/dev/null || true
    hash -r
    found=$(command -v "$cmd" 2>/dev/null || true)
  fi
  [ -n "$found" ] || unreachable+=("$cmd")
done
if [ ${#unreachable[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ] && [ -d /usr/local/bin ] && [[ ":$PATH:" == *":/usr/local/bin:"* ]]; then
    for cmd in "${unreachable[@]}"; do ln -sf "$scripts_dir/$cmd" "/usr/local/bin/$cmd"; done
    echo "setup: linked ${unreachable[*]} from $scripts_dir into /usr/local/bin"
  else
    echo "setup: ${unreachable[*]} are installed in $scripts_dir, which is not on PATH:" \
         "add it (export PATH=\"$scripts_dir:\$PATH\") or run them as $PYTHON -m dcdc," \
         "$PYTHON -m dcdc_sitl, $PYTHON -m dcdc.mavlink"
  fi
fi
