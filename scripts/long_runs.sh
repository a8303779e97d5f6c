#!/bin/sh
# The long runs of results/ on a two-core machine, started (or resumed: finished runs are
# skipped, interrupted ones continue from their checkpoint bit for bit) in the background:
# one core for the paper's own drums (studies/paper40.toml, one run at a time: Fig. 4a
# first), one core for the s = 0.1 re-runs of the scaled studies still to finish (fig5_fast, then
# fig4; fig5 is complete), one after the other.
# Logs: logs/paper40.log, logs/rescaled.log. Stop with: kill -- -<pid> (the printed pids);
# each run keeps its last checkpoint (written every output.checkpoint_interval seconds).
#   scripts/long_runs.sh            start both chains
#   ./drumdem study studies/paper40.toml --dry-run     how far each run is
set -eu
cd "$(dirname "$0")/.."
mkdir -p logs
setsid nohup ./drumdem study studies/paper40.toml --jobs 1 --threads 1 > logs/paper40.log 2>&1 &
echo "paper40: pid $!"
setsid nohup sh -c './drumdem study studies/fig5_fast.toml --jobs 1 --threads 1 &&
                   ./drumdem study studies/fig4.toml --jobs 1 --threads 1' > logs/rescaled.log 2>&1 &
echo "rescaled studies (fig5_fast, fig4): pid $!"
