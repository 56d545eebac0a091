#!/usr/bin/env bash
# Mutation testing (mutmut 3) against the fast tier, module by module: see docs/mutation.md.
#   scripts/mutation.sh [MODULE...]     e.g. scripts/mutation.sh src/relnet_marl/replay.py
# Prints killed / survived / total per module and the surviving mutants' names.
set -euo pipefail
cd "$(dirname "$0")/.."
exec python scripts/mutation.py "$@"
