#!/bin/sh
# What `make test` needs from the system, each piece checked on its own, and only the
# missing ones asked of apt:
#   chromium     the browser tests (Debian's package; never a test tool's own download)
#   opencv-doc   Debian's real chessboard photographs (examples/data/left01.jpg ...)
#   node, npm    node-mavlink, the independent MAVLink decoder the driver is checked against
# Node.js often comes from NodeSource with npm bundled, and Debian's npm conflicts with
# that nodejs: apt is never asked for npm when an npm is on the PATH, nor beside a
# Node.js that is not Debian's own package.
#
# It prints what it found and what it installs. Settings (for its own test,
# tests/test_setup.py): OPENCV_DOC_DATA (where the photographs are), APT_GET (the apt
# command), DPKG_QUERY (the package query), SUDO (prefix; default: sudo unless root).
set -eu

OPENCV_DOC_DATA=${OPENCV_DOC_DATA:-/usr/share/doc/opencv-doc/examples/data}
APT_GET=${APT_GET:-apt-get}
DPKG_QUERY=${DPKG_QUERY:-dpkg-query}
if [ -z "${SUDO+set}" ]; then
    if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
fi

have() { command -v "$1" >/dev/null 2>&1; }

found=""
missing=""
add_found() { found="$found $1"; }
add_missing() { missing="$missing $1"; }

if have chromium; then add_found chromium; else add_missing chromium; fi
if [ -f "$OPENCV_DOC_DATA/left01.jpg" ]; then add_found opencv-doc; else add_missing opencv-doc; fi
if have node; then add_found node; else add_missing nodejs; fi
if have npm; then
    add_found npm
elif ! have node; then
    add_missing npm  # Debian's nodejs and npm, together
else
    # a node without npm: Debian's npm only goes beside Debian's own nodejs package
    version=$($DPKG_QUERY -W -f='${Version}' nodejs 2>/dev/null || true)
    case "$version" in
        "" | *nodesource*)
            echo "system-deps: error: $(command -v node) has no npm beside it, and Debian's npm" >&2
            echo "  cannot go beside a Node.js that is not Debian's package (nodejs $version)." >&2
            echo "  Install npm for that Node.js (NodeSource's nodejs bundles it)." >&2
            exit 1
            ;;
        *) add_missing npm ;;
    esac
fi

echo "system-deps: found:${found:- nothing}"
if [ -z "$missing" ]; then
    echo "system-deps: nothing to install"
    exit 0
fi
echo "system-deps: installing:$missing"
# shellcheck disable=SC2086 # word splitting of the package list is intended
$SUDO $APT_GET update -q
# shellcheck disable=SC2086
$SUDO $APT_GET install -y -q $missing
