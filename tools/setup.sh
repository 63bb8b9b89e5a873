#!/usr/bin/env bash
# Set up tprl on a fresh machine: the system library open3d needs, then .venv with the package.
# Called by `make`; safe to run again (it only does what is missing).
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
VENV=.venv

have_libusb() {
    ldconfig -p 2>/dev/null | grep -q 'libusb-1\.0\.so\.0' && return 0
    # ldconfig may be missing (or its cache stale) on minimal images: look for the file itself
    compgen -G '/usr/lib/*/libusb-1.0.so.0' >/dev/null || compgen -G '/lib/*/libusb-1.0.so.0' >/dev/null \
        || compgen -G '/usr/lib/libusb-1.0.so.0' >/dev/null || compgen -G '/usr/local/lib/libusb-1.0.so.0' >/dev/null
}

if [ "$(uname -s)" = Linux ] && ! have_libusb; then
    echo "setup: open3d needs the system library libusb-1.0-0, which is missing; installing it"
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    elif command -v sudo >/dev/null && sudo -n true 2>/dev/null && command -v apt-get >/dev/null; then
        sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    else
        echo "setup: cannot install it from here (not root, no password-less sudo, or no apt-get)." >&2
        echo "setup: install it yourself, then run make again:" >&2
        echo "         Debian/Ubuntu: sudo apt-get install libusb-1.0-0" >&2
        echo "         Fedora/RHEL:   sudo dnf install libusb1" >&2
        echo "         Arch:          sudo pacman -S libusb" >&2
        exit 1
    fi
    have_libusb || { echo "setup: libusb-1.0-0 is still not found after installing it" >&2; exit 1; }
fi

if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    echo "setup: tprl needs Python 3.11 or newer; set PYTHON=/path/to/python3.11" >&2
    exit 1
fi
if [ ! -x "$VENV/bin/python" ]; then
    echo "setup: creating $VENV"
    "$PYTHON" -m venv "$VENV"
fi
echo "setup: installing tprl and its dependencies into $VENV (first time: a few minutes)"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e ".[dev,sfm,viz]"
"$VENV/bin/python" -c 'import open3d, igl, pymeshlab' \
    || { echo "setup: the dependencies installed but do not import (see the error above)" >&2; exit 1; }
echo "setup: done"
