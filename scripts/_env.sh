# Shared by scripts/view and scripts/test: create .venv and install hexview into it.
# Usage: HEXVIEW_EXTRAS=test source scripts/_env.sh   (extras by variable: a sourced file
# would otherwise see the caller's own arguments as its "$1")
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
extras=${HEXVIEW_EXTRAS:-}
spec="."
[ -n "$extras" ] && spec=".[$extras]"
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e "$spec"
