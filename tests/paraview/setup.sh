#!/bin/sh
# Prepares a Debian 12 machine for tests/test_paraview.py and builds the ParaView plugin.
#
#   tests/paraview/setup.sh          install what is missing (as root), then build the plugin
#   tests/paraview/setup.sh build    only (re)build the plugin
#
# The plugin is built into $MODALMORPH_PLUGIN_BUILD (default build/plugin); its path is printed on
# the last line. Packages already installed and an up-to-date build are left alone, so a second run
# takes a second or two.
set -eu

ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${MODALMORPH_PLUGIN_BUILD:-$ROOT/build/plugin}

# ParaView 5.11 with its Python, numpy, scipy and threadpoolctl (one BLAS thread for small models:
# python/modalmorph/threads.py) for the filters, xvfb for rendering; the rest is
# what paraview_add_plugin needs (ParaView's CMake files look for MPI and double-conversion headers).
PACKAGES="paraview python3-paraview python3-numpy python3-scipy python3-threadpoolctl xvfb xauth
paraview-dev libopenmpi-dev libdouble-conversion-dev cmake g++ ninja-build"

install_packages() {
    missing=""
    for package in $PACKAGES; do
        if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed"; then
            missing="$missing $package"
        fi
    done
    if [ -z "$missing" ]; then
        return
    fi
    if [ "$(id -u)" != 0 ]; then
        echo "setup.sh: missing Debian packages:$missing; run this script as root" >&2
        exit 1
    fi
    echo "setup.sh: installing$missing" >&2
    apt-get update -q
    # shellcheck disable=SC2086  # the list is meant to split
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $missing
}

build_plugin() {
    if [ ! -f "$BUILD/build.ninja" ]; then
        cmake -S "$ROOT" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release >&2
    fi
    cmake --build "$BUILD" >&2
    find "$BUILD" -name ModalMorph.so -path "*plugins*" | head -n 1
}

case "${1:-all}" in
    all) install_packages; build_plugin ;;
    build) build_plugin ;;
    *) echo "usage: $0 [all|build]" >&2; exit 2 ;;
esac
