#!/usr/bin/env bash
# Installs Intel oneMKL's runtime (the single dynamic library libmkl_rt plus the sequential
# threading layer and the CPU-specific kernels it dispatches to at run time) from the `mkl`
# wheel on PyPI into vendor/mkl-$MKL_VER/lib. The learner loads it at run time for its GEMMs
# (crates/learn/src/blas.rs) and falls back to the `gemm` crate where it is absent, so nothing
# fails without it; it is only faster. Idempotent: a second run does nothing. Needs python3 with pip.
set -euo pipefail
MKL_VER="${MKL_VER:-2026.2.2}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEST="$ROOT/vendor/mkl-$MKL_VER"
LIBS="rt core intel_lp64 sequential def mc3 avx2 avx512 avx10"
if [ -f "$DEST/lib/libmkl_rt.so.3" ]; then
  exit 0
fi
echo "setup: fetching the oneMKL $MKL_VER runtime from the mkl==$MKL_VER wheel (about 230 MB)" >&2
TMP="$(mktemp -d)"; trap 'rm -rf "$TMP"' EXIT
python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
  --platform manylinux_2_28_x86_64 --python-version 3.11 "mkl==$MKL_VER" -d "$TMP"
python3 - "$TMP"/mkl-"$MKL_VER"-*.whl "$DEST.partial" "$LIBS" <<'PY'
import sys, zipfile, pathlib
whl, dest, libs = sys.argv[1], pathlib.Path(sys.argv[2]), sys.argv[3].split()
(dest / "lib").mkdir(parents=True, exist_ok=True)
wanted = {f"libmkl_{l}.so.3": l for l in libs}
with zipfile.ZipFile(whl) as z:
    for n in z.namelist():
        base = n.rsplit("/", 1)[-1]
        if base in wanted and "/lib/" in n:
            (dest / "lib" / base).write_bytes(z.read(n)); wanted.pop(base)
        elif base == "LICENSE.txt" and n.endswith(".dist-info/LICENSE.txt"):
            (dest / base).write_bytes(z.read(n))
if wanted:
    sys.exit(f"setup: {whl} lacks {sorted(wanted)}")
PY
rm -rf "$DEST"; mv "$DEST.partial" "$DEST"   # atomic: a half-extracted runtime never looks installed
echo "setup: oneMKL runtime in $DEST" >&2
