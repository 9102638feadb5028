#!/usr/bin/env bash
# Makes the project's virtual environment ready: creates it on first use, re-installs the
# project when pyproject.toml changed, and installs the system libraries that headless
# rendering and the multi-host tests need (as root, only when missing).
# Environment: SAGURI_VENV (default <repo>/.venv), SAGURI_PYTHON (default: python3.11 or python3).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="${SAGURI_VENV:-$root/.venv}"

need_pkgs=()
ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' || need_pkgs+=(libegl1 libgl1 libegl-mesa0)
ldconfig -p 2>/dev/null | grep -q 'libOSMesa.so' || need_pkgs+=(libosmesa6)
command -v openssl >/dev/null || need_pkgs+=(openssl)
command -v ip >/dev/null || need_pkgs+=(iproute2)
if [ ${#need_pkgs[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "bootstrap: installing system packages: ${need_pkgs[*]}" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_pkgs[@]}") >&2 \
      || echo "bootstrap: could not install ${need_pkgs[*]}; rendering may fall back or fail" >&2
  else
    echo "bootstrap: missing system packages (install them): ${need_pkgs[*]}" >&2
  fi
fi

python="${SAGURI_PYTHON:-}"
if [ -z "$python" ]; then
  for candidate in python3.11 python3.12 python3.13 python3; do
    if command -v "$candidate" >/dev/null && "$candidate" -c \
        'import sys; sys.exit(0 if (3, 11) <= sys.version_info[:2] < (3, 14) else 1)'; then
      python="$candidate"; break
    fi
  done
fi
[ -n "$python" ] || { echo "bootstrap: need Python 3.11-3.13 (set SAGURI_PYTHON)" >&2; exit 1; }

if [ ! -x "$venv/bin/python" ]; then
  echo "bootstrap: creating $venv" >&2
  "$python" -m venv "$venv"
fi
stamp="$venv/.saguri-installed"
want=$(sha256sum "$root/pyproject.toml" | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  log="$venv/pip-install.log"  # pip's and the build's warnings: shown only if it fails
  echo "bootstrap: installing saguri and its dependencies into $venv (log: $log)" >&2
  if ! { "$venv/bin/python" -m pip install -q --upgrade pip \
         && "$venv/bin/python" -m pip install -q -e "$root[test,bench]"; } >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "bootstrap: installing into $venv failed (the whole log: $log)" >&2
    exit 1
  fi
  echo "$want" > "$stamp"
fi
