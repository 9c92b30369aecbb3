#!/usr/bin/env bash
# granmod against LAMMPS on the `granmod bench md` system: pressures from the same start and the
# throughput of both on one core, measured in this invocation. Not part of the tests.
#   bench/lammps_compare.sh [--n 3000] [--steps 20000] [--short 100] [--repeats 3] [--json]
# Needs `lmp` (Debian: apt-get install -y lammps) and granmod's Python (PYTHON, default python3).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if ! command -v "${LMP:-lmp}" >/dev/null 2>&1; then
    echo "lammps_compare: no 'lmp' on PATH (apt-get update && apt-get install -y lammps)" >&2
    exit 3
fi
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
exec "${PYTHON:-python3}" "$here/lammps_compare.py" --lmp "$(command -v "${LMP:-lmp}")" "$@"
