#!/usr/bin/env bash
# Installs md3d into a virtual environment: system libraries, then torch (TORCH_SPEC), then the package
# with torch held at the installed build so no other torch build is pulled in.
set -euo pipefail
PYTHON=${1:-python3}
VENV=${2:-.venv}
TORCH_SPEC=${3:-torch==2.13.0}
EXTRAS=${4:-dev}

# open3d links libusb-1.0 and libgomp; PyAV and imageio-ffmpeg ship their own ffmpeg.
need=()
for lib in libusb-1.0.so.0 libgomp.so.1; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || need+=("$lib")
done
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing system libraries for: ${need[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 libgomp1 >/dev/null
  else
    echo "missing system libraries (${need[*]}): install the Debian packages libusb-1.0-0 libgomp1" >&2
    exit 1
  fi
fi

[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
# shellcheck disable=SC2086
"$VENV/bin/python" -m pip install -q $TORCH_SPEC
torch_version=$("$VENV/bin/python" -W ignore -c 'import torch; print(torch.__version__.split("+")[0])')
echo "torch==${torch_version}" > "$VENV/torch-constraint.txt"
"$VENV/bin/python" -m pip install -q -c "$VENV/torch-constraint.txt" -e ".[${EXTRAS}]"
echo "md3d installed in $VENV (torch ${torch_version}, extras ${EXTRAS})"
