#!/usr/bin/env bash
# excavision set-up (CONTRACT §1): installs what is missing, then runs the demo or every test.
#   sudo bash scripts/setup.sh demo    # apt packages, .venv, the package; then `excavision demo`
#   sudo bash scripts/setup.sh test    # same install; then ctest (C++), the consumer example, pytest
# Idempotent: what is installed already is not installed again. Nothing is downloaded at run time.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
MODE=${1:-test}
JOBS=${EXCAVISION_JOBS:-$(nproc)}

APT_PACKAGES=(build-essential cmake ninja-build pkg-config python3-venv python3-dev
              libeigen3-dev libopencv-dev libpcl-dev libgtest-dev nlohmann-json3-dev zlib1g-dev)

step() { printf '\n== %s\n' "$*"; }

install_apt() {
  local missing=()
  for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]})); then
    step "apt: installing ${missing[*]}"
    local sudo=""
    [ "$(id -u)" -eq 0 ] || sudo=sudo
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
}

install_python() {
  if [ ! -x .venv/bin/python ]; then
    step "venv: creating .venv"
    python3 -m venv .venv
  fi
  step "venv: build tools and the package (with test extras)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q "scikit-build-core>=0.10" "pybind11>=2.12" ninja
  # Regular (non-editable) install: the tests run against what a user gets from `pip install .`.
  CMAKE_BUILD_PARALLEL_LEVEL=$JOBS .venv/bin/python -m pip install -q --no-build-isolation ".[test]"
}

run_cpp_tests() {
  step "C++: build, ctest"
  cmake -S . -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release -DEXCAVISION_BUILD_TESTS=ON \
        -DCMAKE_INSTALL_PREFIX="$ROOT/build/install" > build/cmake-configure.log
  cmake --build build/cpp -j "$JOBS"
  ctest --test-dir build/cpp --output-on-failure -j "$JOBS"
  step "C++: install, then build and run examples/controller against the installed tree"
  rm -rf build/install build/controller
  cmake --install build/cpp > /dev/null
  cmake -S examples/controller -B build/controller -G Ninja -DCMAKE_PREFIX_PATH="$ROOT/build/install" \
        > build/controller-configure.log
  cmake --build build/controller -j "$JOBS"
  rm -rf build/controller-data
  .venv/bin/python examples/controller/make_sample.py build/controller-data
  # The consumer's build RPATH points at the installed library: no LD_LIBRARY_PATH needed.
  build/controller/excavision_controller build/controller-data/test/000001 0
}

run_python_tests() {
  step "Python: pytest"
  .venv/bin/python -m pytest
}

case "$MODE" in
  demo)
    install_apt
    mkdir -p build
    install_python
    step "demo"
    .venv/bin/excavision demo --out build/demo --force
    ;;
  test)
    install_apt
    mkdir -p build
    install_python
    run_cpp_tests
    run_python_tests
    ;;
  *)
    echo "usage: $0 demo|test" >&2
    exit 2
    ;;
esac
