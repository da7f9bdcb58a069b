#!/bin/sh
# Installs Debian's numpy 1.24 / scipy 1.10 stack (the one ParaView 5.11 runs on) so the core's
# tests can run on it with /usr/bin/python3. Packages already installed are left alone.
set -eu
PACKAGES="python3 python3-numpy python3-scipy python3-threadpoolctl python3-pytest python3-hypothesis"
missing=""
for package in $PACKAGES; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing="$missing $package"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" != 0 ]; then
    echo "tests/debian/setup.sh: missing Debian packages:$missing; run as root" >&2
    exit 1
fi
apt-get update -q
# shellcheck disable=SC2086
DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $missing
