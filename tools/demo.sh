#!/usr/bin/env bash
# make demo: the closed loop on the simulated proving ground (see `hdif demo --help`).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
set +u
# shellcheck disable=SC1091
source "$root/tools/env.sh"
set -u
cd "$root"
exec python3 -m hdif.cli demo "$@" ${DEMO_ARGS:-}
