#!/bin/sh
# The long runs of results/ on a two-core machine, started (or resumed: finished runs are
# skipped, interrupted ones continue from their checkpoint bit for bit) in the background.
# While the s = 0.1 re-runs of the scaled studies are not all complete, one run per core:
#   core 1: the paper's own drums (studies/paper40.toml, one run at a time: Fig. 4a first);
#   core 2: the re-runs with the slip cap still to finish, one after the other, the short
#           studies first (fig5_fast, fig2, fig2_fast at s = 0.1, the stiffness check, then
#           fig4 with its 19 000- and 38 000-grain drums; fig5 is complete), then it joins
#           core 1 on paper40's runs.
# Once they are complete: one run at a time on both cores (--threads 2, bit-identical to one
# thread), paper40's runs then Fig. 4b. Measured on the Fig. 4a drum's own state (2 vCPU
# Xeon host, 4 pairs): one run on two threads does 0.77-0.93 (median ~0.90) of the
# particle-steps of two one-thread runs side by side; in exchange one checkpoint of 38 000
# grains changes per sitting instead of two, which halves what each sitting's checkpoint
# commit adds to the repository's history (~3 MB instead of ~6: the history must stay
# under 512 MiB packed for the ~40 sittings paper40 still needs), and each run ends in
# about half the wall time.
# Then the paper's Fig. 4b (studies/fig4b.toml, 190 476 grains: days of one core). Two study
# processes share a study: a run one of them holds is left to it, the other takes the next
# (docs/commands.md, study); a run shared between studies (same config hash) is made once
# (`study.reuse`).
# Logs: logs/paper40.log, logs/rescaled.log. Stop with: kill -- -<pid> (the printed pids);
# each run keeps its last checkpoint (written every output.checkpoint_interval seconds).
#   scripts/long_runs.sh            start (or resume) the chains (refused while those of the
#                                   last start still run: logs/long_runs.pids)
#   ./drumdem study studies/paper40.toml --dry-run     how far each run is
set -eu
cd "$(dirname "$0")/.."
mkdir -p logs
# Started twice, a second set of chains would take the runs the first does not hold yet
# (three runs on two cores): refuse while a chain of the last start still lives.
PIDS=logs/long_runs.pids
if [ -f "$PIDS" ]; then
    for pid in $(cat "$PIDS"); do
        if [ -r "/proc/$pid/cmdline" ] && tr '\0' ' ' < "/proc/$pid/cmdline" | grep -q "drumdem study"; then
            echo "long_runs.sh: the chains started before still run (pid $pid; all: $(tr '\n' ' ' < "$PIDS"))"
            echo "  stop them first with: kill -- -$pid   (each run keeps its last checkpoint)"
            exit 0
        fi
    done
fi
: > "$PIDS"
RESCALED="fig5_fast fig2 fig2_fast stiffness fig4"
# exit 0 when every run of the re-run studies is complete (read-only: nothing is run)
rescaled_done() {
    PYTHONPATH="$PWD/python" /usr/bin/python3 - $RESCALED <<'PY'
import sys
from drumdem.study import Study, point_status
for name in sys.argv[1:]:
    study = Study.from_file(f"studies/{name}.toml")
    root = study.default_root()
    if any(point_status(study.folder(p, root), p.hash) != "done" for p in study.points):
        sys.exit(1)
PY
}
if rescaled_done; then
    setsid nohup sh -c './drumdem study studies/paper40.toml --jobs 1 --threads 2
                       ./drumdem study studies/fig4b.toml --jobs 1 --threads 2' > logs/paper40.log 2>&1 &
    echo $! >> "$PIDS"
    echo "re-runs complete; paper40, then Fig. 4b, one run at a time on 2 threads: pid $!"
    exit 0
fi
# `study` exits 1 while another process still holds one of its runs: the chain goes on then
setsid nohup sh -c './drumdem study studies/paper40.toml --jobs 1 --threads 1
                   ./drumdem study studies/fig4b.toml --jobs 1 --threads 1' > logs/paper40.log 2>&1 &
echo $! >> "$PIDS"
echo "paper40, then Fig. 4b: pid $!"
setsid nohup sh -c "for s in $RESCALED; do
                       ./drumdem study studies/\$s.toml --jobs 1 --threads 1 || exit 1
                   done
                   ./drumdem study studies/paper40.toml --jobs 1 --threads 1
                   ./drumdem study studies/fig4b.toml --jobs 1 --threads 1" > logs/rescaled.log 2>&1 &
echo $! >> "$PIDS"
echo "rescaled studies ($RESCALED), then paper40, then Fig. 4b: pid $!"
