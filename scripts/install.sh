#!/usr/bin/env bash
# One install step for every entry point (make test / make quickstart / CI).
#  1. the system library open3d's wheel needs (libusb-1.0), installed via apt when we can;
#  2. a virtualenv (VENV, default .venv);
#  3. torch: kept as it is when importable (a user's own CUDA build), else the CPU wheel 2.13.0;
#  4. the package with its dev extras, with the installed torch pinned by a constraint so no
#     dependency can swap in a multi-GB CUDA build.
set -euo pipefail
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
TORCH_VERSION=${TORCH_VERSION:-2.13.0}

# read the whole cache first: `ldconfig -p | grep -q` under pipefail fails by SIGPIPE when grep
# exits at its first match
have_libusb() { local cache; cache=$(ldconfig -p 2>/dev/null || true); [[ $cache == *libusb-1.0.so.0* ]]; }
if ! have_libusb; then
  echo "[install] open3d needs the system library libusb-1.0; installing Debian package libusb-1.0-0"
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get install -y -qq libusb-1.0-0 >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq libusb-1.0-0 >/dev/null; }) || true
  elif command -v sudo >/dev/null && command -v apt-get >/dev/null; then
    sudo apt-get install -y -qq libusb-1.0-0 >/dev/null || true
  fi
  if ! have_libusb; then
    echo "[install] ERROR: libusb-1.0.so.0 is missing and could not be installed automatically." >&2
    echo "[install] Install it yourself: Debian/Ubuntu 'sudo apt-get install libusb-1.0-0'," >&2
    echo "[install] Fedora 'sudo dnf install libusb1', macOS 'brew install libusb', then re-run." >&2
    exit 1
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  if "$PYTHON" -c "import torch" >/dev/null 2>&1; then
    echo "[install] $PYTHON already has torch: creating $VENV with --system-site-packages to keep it"
    "$PYTHON" -m venv --system-site-packages "$VENV"
  else
    "$PYTHON" -m venv "$VENV"
  fi
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
constraints="$VENV/torch-constraint.txt"
stamp="$VENV/.graspnet2-install-stamp"

# pip resolves every dependency again even when nothing changed (about 40 s), and importing
# torch, open3d and pybullet to check them takes another 15 s: skip both while the dependency
# list (pyproject.toml) and the installed torch (read from its metadata, no import) are those of
# the last install that passed the import check below. The package is editable, so source
# changes need no reinstall.
installed_torch() {
  "$VENV/bin/python" -c 'import importlib.metadata as m; print("torch==" + m.version("torch"))' 2>/dev/null
}
install_hash() { cat pyproject.toml "$constraints" | sha256sum | cut -d' ' -f1; }
# The package is editable, so pip compiles none of it, and where PYTHONDONTWRITEBYTECODE is set
# (as on the machines this project is tested on) no process writes bytecode either: every test
# worker, subprocess and spawned worker compiled src/ again. Compile it here (about 1 s, 0.1 s
# when up to date: only changed files are recompiled). Bytecode is a cache: Python recompiles
# a file whose source changed since.
compile_sources() { [ ! -x "$VENV/bin/python" ] || "$VENV/bin/python" -m compileall -q src >/dev/null || true; }
if [ -f "$stamp" ] && [ -f "$constraints" ] && [ "$(installed_torch)" = "$(cat "$constraints")" ] \
  && [ "$(install_hash)" = "$(cat "$stamp")" ] \
  && "$VENV/bin/python" -c "import graspnet2" >/dev/null 2>&1; then
  echo "[install] dependencies unchanged since the last install ($(cat "$constraints"), pyproject.toml): skipped"
  compile_sources
  exit 0
fi

if "$VENV/bin/python" -c "import torch" >/dev/null 2>&1; then
  echo "[install] keeping installed torch $("$VENV/bin/python" -c 'import torch; print(torch.__version__)')"
else
  echo "[install] installing torch==$TORCH_VERSION (CPU wheel)"
  "${PIP[@]}" install "torch==$TORCH_VERSION" 2>&1 | grep -v -E "^WARNING: Location|is ignored" || true
fi
"$VENV/bin/python" -c 'import torch; print(f"torch=={torch.__version__}")' > "$constraints"
rm -f "$stamp"
"${PIP[@]}" install -c "$constraints" -e ".[dev]" 2>&1 | grep -v -E "^WARNING: Location|is ignored" || true
"$VENV/bin/python" -c "import graspnet2, torch, open3d, pybullet, fcl, trimesh, rerun; print('[install] ok: torch', torch.__version__)" 2>&1 | grep -v -E "^pybullet build time"
install_hash > "$stamp"
compile_sources
