#!/usr/bin/env bash
# Writes the microscopic scale studies of issue 19 (t_settle = t_average = 0.002 s, no steady-state
# detection, CPU): 126 integration steps per instance, so that the bookkeeping around the engine
# shows. n = 1e4, 1e5, 1e6, 1e7 instances. Usage: benches/scale/make.sh DIR
set -euo pipefail
dir=${1:?usage: make.sh DIR}
mkdir -p "$dir"
study() { # name omega_steps mass_steps e_count
    local e
    e=$(python3 -c "n=$4; print(', '.join(str(round(0.080 + 0.001*i, 6)) for i in range(n)))")
    cat >"$dir/$1.toml" <<TOML
name = "$1"
description = "issue 19 scale benchmark: $2 omega x $3 feed masses x $4 eccentricities, 126 steps each"
backend = "cpu"
t_settle = 0.002
t_average = 0.002
settle_window = 0.0

[axes]
omega = { from = 120.0, to = 160.0, steps = $2 }
feed_mass = { from = 5.0, to = 55.0, steps = $3 }
eccentricity = [$e]
TOML
}
study scale-1e4 100 100 1
study scale-1e5 1000 100 1
study scale-1e6 1000 100 10
study scale-1e7 1000 1000 10
