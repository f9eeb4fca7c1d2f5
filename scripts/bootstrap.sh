#!/usr/bin/env bash
# Create .venv/ at the repository root with everything flexdrake needs, on a fresh machine.
# Idempotent: does nothing when .venv/ is already up to date with pyproject.toml.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

# 1. System packages, from Debian: libusb-1.0 (open3d's wheel links against it), chromium
#    (the real browser the Meshcat replays are tested in, driven by playwright) and a Java
#    runtime (MPXJ reads and writes P6 XER and MS Project MSPDI schedules through JPype).
need=()
/sbin/ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || need+=(libusb-1.0-0)
command -v chromium >/dev/null || need+=(chromium)
command -v java >/dev/null || need+=(default-jre-headless)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "bootstrap: installing ${need[*]} (system packages)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q "${need[@]}" >/dev/null 2>&1 \
      || { apt-get update -q >/dev/null && apt-get install -y -q "${need[@]}" >/dev/null; }
  else
    echo "bootstrap: flexdrake needs the system packages ${need[*]}, which are missing." >&2
    echo "bootstrap: run this, then try again:  sudo apt-get install -y ${need[*]}" >&2
    exit 1
  fi
fi

# 2. Python 3.11 (Drake 1.51.1 is the newest release with wheels for it).
py=""
for cand in python3.11 python3; do
  if command -v "$cand" >/dev/null && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    py="$cand"; break
  fi
done
if [ -z "$py" ]; then
  echo "bootstrap: Python 3.11 not found (need python3.11 on PATH)." >&2
  exit 1
fi

# 3. The virtual environment, re-synced whenever pyproject.toml changes.
stamp=.venv/.flexdrake-installed
if [ ! -x .venv/bin/python ]; then
  echo "bootstrap: creating .venv with $($py --version)"
  "$py" -m venv .venv
fi
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "bootstrap: installing flexdrake and its dependencies into .venv (about a minute)"
  .venv/bin/python -m pip install -q --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
  .venv/bin/python -m pip install -q -e ".[dev]" 2>&1 | grep -v '^WARNING: Location' || true
  .venv/bin/python -c "import pydrake, open3d, trimesh, toppra, ompl, flexdrake" \
    || { echo "bootstrap: installation failed" >&2; exit 1; }
  touch "$stamp"
fi
