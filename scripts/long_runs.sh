#!/bin/sh
# The long runs of results/ on a two-core machine, started (or resumed: finished runs are
# skipped, interrupted ones continue from their checkpoint bit for bit) in the background:
# one core for the paper's own drums (studies/paper40.toml, one run at a time: Fig. 4a
# first), one core for the re-runs of the scaled studies with the slip cap still to finish, one after
# the other (fig5_fast, fig4, fig2, fig2_fast at s = 0.1, the stiffness check; fig5 is
# complete); then the paper's Fig. 4b (studies/fig4b.toml, 190 476 grains: days of one core).
# Runs shared between studies (same config hash) are made once: `study.reuse`.
# Logs: logs/paper40.log, logs/rescaled.log. Stop with: kill -- -<pid> (the printed pids);
# each run keeps its last checkpoint (written every output.checkpoint_interval seconds).
#   scripts/long_runs.sh            start both chains
#   ./drumdem study studies/paper40.toml --dry-run     how far each run is
set -eu
cd "$(dirname "$0")/.."
mkdir -p logs
setsid nohup ./drumdem study studies/paper40.toml --jobs 1 --threads 1 > logs/paper40.log 2>&1 &
echo "paper40: pid $!"
setsid nohup sh -c 'for s in fig5_fast fig4 fig2 fig2_fast stiffness fig4b; do
                       ./drumdem study studies/$s.toml --jobs 1 --threads 1 || exit 1
                   done' > logs/rescaled.log 2>&1 &
echo "rescaled studies (fig5_fast, fig4, fig2, fig2_fast, stiffness), then Fig. 4b: pid $!"
