#!/bin/sh
# The long runs of results/ on a two-core machine, started (or resumed: finished runs are
# skipped, interrupted ones continue from their checkpoint bit for bit) in the background:
# one chain, one run at a time on both threads (--threads 2; the native engine's results do
# not depend on the thread count, so a run started on one thread continues on two bit for
# bit):
#   1. the s = 0.1 re-runs of the scaled studies with the slip cap still to finish (fig5_fast,
#      fig2, fig2_fast, stiffness, fig4: complete studies are skipped at once);
#   2. the paper's own drums (studies/paper40.toml: Fig. 4a, the periodic drum, Fig. 2; its
#      point 4 is Fig. 4b, read from results/fig4b and never run there);
#   3. the paper's Fig. 4b (studies/fig4b.toml, 190 476 grains: ~60 h of both cores).
# Why one run on two threads: on the 2-vCPU EPYC host, Fig. 4a's drum alone on two threads did
# 1.87e7 particle-steps/s, where it did 6.7e6 on one thread beside fig4's L = 20 d drum
# (9.97e6): 1.12x the throughput of the pair (on the Xeon host 0.77-0.93x, median ~0.90), and
# one checkpoint changes per sitting instead of two, which halves what each sitting's
# checkpoint commit adds to the repository's history. A two-thread run wants both cores:
# beside the test suite the same run fell to 2.7e6.
# Two study processes share a study: a run one of them holds is left to it, the other takes
# the next (docs/commands.md, study); a run shared between studies (same config hash) is made
# once (`study.reuse`).
# Log: logs/long_runs.log. Stop with: kill -- -<pid> (the printed pid); each run keeps its
# last checkpoint (written every output.checkpoint_interval seconds).
#   scripts/long_runs.sh            start (or resume) the chain (refused while the chain of
#                                   the last start still runs: logs/long_runs.pids)
#   ./drumdem study studies/paper40.toml --dry-run     how far each run is
set -eu
cd "$(dirname "$0")/.."
mkdir -p logs
# Started twice, a second chain would take a run the first does not hold yet (two runs on
# two threads each, on two cores): refuse while the chain of the last start still lives.
PIDS=logs/long_runs.pids
if [ -f "$PIDS" ]; then
    for pid in $(cat "$PIDS"); do
        if [ -r "/proc/$pid/cmdline" ] && tr '\0' ' ' < "/proc/$pid/cmdline" | grep -q "drumdem study"; then
            echo "long_runs.sh: the chain started before still runs (pid $pid; all: $(tr '\n' ' ' < "$PIDS"))"
            echo "  stop it first with: kill -- -$pid   (each run keeps its last checkpoint)"
            exit 0
        fi
    done
fi
: > "$PIDS"
RESCALED="fig5_fast fig2 fig2_fast stiffness fig4"
# `study` exits 1 while a run is held elsewhere or failed: the re-runs stop the chain then,
# paper40 does not hold back Fig. 4b
setsid nohup sh -c "for s in $RESCALED; do
                       ./drumdem study studies/\$s.toml --jobs 1 --threads 2 || exit 1
                   done
                   ./drumdem study studies/paper40.toml --jobs 1 --threads 2
                   ./drumdem study studies/fig4b.toml --jobs 1 --threads 2" > logs/long_runs.log 2>&1 &
echo $! >> "$PIDS"
echo "one run at a time on both threads: the re-run studies ($RESCALED), paper40, then Fig. 4b: pid $!"
