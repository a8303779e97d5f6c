#!/bin/sh
# The long runs of results/ on a two-core machine, started (or resumed: finished runs are
# skipped, interrupted ones continue from their checkpoint bit for bit) in the background,
# one run per core:
#   core 1: the paper's own drums (studies/paper40.toml, one run at a time: Fig. 4a first);
#   core 2: the re-runs of the scaled studies with the slip cap still to finish, one after
#           the other (fig5_fast, fig4, fig2, fig2_fast at s = 0.1, the stiffness check;
#           fig5 is complete), then it joins core 1 on paper40's runs.
# Then both go on to the paper's Fig. 4b (studies/fig4b.toml, 190 476 grains: days of one
# core). Two study processes share a study: a run one of them holds is left to it, the other
# takes the next (docs/commands.md, study); a run shared between studies (same config hash)
# is made once (`study.reuse`).
# Logs: logs/paper40.log, logs/rescaled.log. Stop with: kill -- -<pid> (the printed pids);
# each run keeps its last checkpoint (written every output.checkpoint_interval seconds).
#   scripts/long_runs.sh            start both chains
#   ./drumdem study studies/paper40.toml --dry-run     how far each run is
set -eu
cd "$(dirname "$0")/.."
mkdir -p logs
# `study` exits 1 while another process still holds one of its runs: the chain goes on then
setsid nohup sh -c './drumdem study studies/paper40.toml --jobs 1 --threads 1
                   ./drumdem study studies/fig4b.toml --jobs 1 --threads 1' > logs/paper40.log 2>&1 &
echo "paper40, then Fig. 4b: pid $!"
setsid nohup sh -c 'for s in fig5_fast fig4 fig2 fig2_fast stiffness; do
                       ./drumdem study studies/$s.toml --jobs 1 --threads 1 || exit 1
                   done
                   ./drumdem study studies/paper40.toml --jobs 1 --threads 1
                   ./drumdem study studies/fig4b.toml --jobs 1 --threads 1' > logs/rescaled.log 2>&1 &
echo "rescaled studies (fig5_fast, fig4, fig2, fig2_fast, stiffness), then paper40, then Fig. 4b: pid $!"
