#!/usr/bin/env bash
# Installs what MuJoCo's offscreen renderer needs on a machine without a GPU: Mesa's software
# OpenGL through EGL, from Debian's packages (../shared/notes/rendering.md). Idempotent.
set -euo pipefail
if ldconfig -p | grep -q 'libEGL.so.1' && ldconfig -p | grep -q 'libEGL_mesa.so.0' \
   && [ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ]; then
  exit 0
fi
echo "setup: installing libegl1 libegl-mesa0 libgl1-mesa-dri for offscreen rendering" >&2
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
