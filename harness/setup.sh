# Shared by harness/run and tests/run: install missing Debian packages,
# configure build/ when absent or stale, compile. Sourced, not executed.
# Usage: vplane_setup [extra meson -D options...]

VPLANE_PACKAGES=(
  meson ninja-build pkg-config g++
  libopenvdb-dev libboost-dev libopenvdb-tools
  libopenimageio-dev openimageio-tools
  libceres-dev libeigen3-dev libgoogle-glog-dev
  libglm-dev libtbb-dev nlohmann-json3-dev libblosc-dev libimath-dev
  libnifti2-dev libteem-dev mricron-data
  libgtest-dev libbenchmark-dev
  python3-matplotlib python3-numpy
  libcpp-httplib-dev
  chromium chromium-driver python3-selenium
)

# What `harness/run peer` alone needs (VTK's CPU ray caster and a virtual X
# server for its window): about 20 MB of downloads with MPI and Qt libraries
# behind them, so they are not in VPLANE_PACKAGES and tests/run does not pay
# for them on a fresh machine.
VPLANE_PEER_PACKAGES=(python3-vtk9 xvfb)

vplane_root() { cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd; }

# vplane_install_packages [PACKAGE...]: the listed ones (default VPLANE_PACKAGES).
vplane_install_packages() {
  local missing=() wanted=("$@")
  [ ${#wanted[@]} -eq 0 ] && wanted=("${VPLANE_PACKAGES[@]}")
  for p in "${wanted[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" -ne 0 ]; then
    echo "vplane: missing Debian packages; run as root:" >&2
    echo "  apt-get install -y ${missing[*]}" >&2
    return 1
  fi
  echo "vplane: installing ${missing[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2 || return 1
  apt-get install -y -qq "${missing[@]}" >&2 || return 1
}

# vplane_build BUILDDIR [meson -D options...]
vplane_build() {
  local dir="$1"; shift
  local root; root="$(vplane_root)"
  if [ ! -f "$root/$dir/build.ninja" ]; then
    rm -rf "${root:?}/$dir"
    meson setup "$root/$dir" "$root" "$@" >&2 || return 1
  elif [ $# -gt 0 ]; then
    meson configure "$root/$dir" "$@" >&2 || return 1
  fi
  # Ninja re-runs meson itself when a meson.build changed (a stale build/).
  ninja -C "$root/$dir" >&2 || return 1
}
