#!/usr/bin/env bash
# Creates (or updates) the Python venv: Debian's interpreter, so rospy/rosbag and the message
# packages are visible through --system-site-packages, plus requirements.txt from pip.
set -euo pipefail
venv="$1"; req="$2"
if [ ! -x "$venv/bin/python3" ]; then
  echo "[hdif] creating venv $venv"
  /usr/bin/python3 -m venv --system-site-packages "$venv"
fi
echo "[hdif] installing Python requirements into $venv (torch is large: about a minute)"
"$venv/bin/python3" -m pip install -q --disable-pip-version-check -r "$req" 2> >(grep -v "is ignored: it is neither" >&2)
"$venv/bin/python3" -c "import torch, torchvision, safetensors, numpy, scipy, rospy, rosbag; print('[hdif] venv ok: torch', torch.__version__)"
