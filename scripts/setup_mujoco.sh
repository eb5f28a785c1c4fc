#!/usr/bin/env bash
# Installs the MuJoCo runtime (libmujoco.so + headers) from the `mujoco` wheel on PyPI into
# vendor/mujoco-$MJ_VER. Idempotent: a second run does nothing. Needs python3 with pip.
set -euo pipefail
MJ_VER="${MJ_VER:-3.17.0}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEST="$ROOT/vendor/mujoco-$MJ_VER"
if [ -f "$DEST/lib/libmujoco.so.$MJ_VER" ] && [ -e "$DEST/lib/libmujoco.so" ]; then
  exit 0
fi
echo "setup: fetching the MuJoCo $MJ_VER runtime from the mujoco==$MJ_VER wheel" >&2
TMP="$(mktemp -d)"; trap 'rm -rf "$TMP"' EXIT
# Every cp3xx manylinux wheel carries the same libmujoco; pinning platform and python makes the
# local python version irrelevant.
python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
  --platform manylinux_2_28_x86_64 --python-version 3.11 "mujoco==$MJ_VER" -d "$TMP"
python3 - "$TMP"/mujoco-"$MJ_VER"-*.whl "$DEST.partial" "$MJ_VER" <<'PY'
import sys, zipfile, pathlib, os
whl, dest, ver = sys.argv[1], pathlib.Path(sys.argv[2]), sys.argv[3]
(dest / "lib").mkdir(parents=True, exist_ok=True)
found = False
with zipfile.ZipFile(whl) as z:
    for n in z.namelist():
        if n == f"mujoco/libmujoco.so.{ver}":
            (dest / "lib" / os.path.basename(n)).write_bytes(z.read(n)); found = True
        elif n.startswith("mujoco/include/") and not n.endswith("/"):
            p = dest / n[len("mujoco/"):]; p.parent.mkdir(parents=True, exist_ok=True); p.write_bytes(z.read(n))
if not found:
    sys.exit(f"setup: {whl} has no mujoco/libmujoco.so.{ver}")
PY
ln -sf "libmujoco.so.$MJ_VER" "$DEST.partial/lib/libmujoco.so"
rm -rf "$DEST"; mv "$DEST.partial" "$DEST"   # atomic: a half-extracted runtime never looks installed
echo "setup: MuJoCo runtime in $DEST" >&2
