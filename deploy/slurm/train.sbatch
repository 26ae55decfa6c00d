#!/usr/bin/env bash
# A training run on Slurm: R data-parallel learner ranks (one Slurm task each, `mpirun` inside
# the allocation), which checkpoint before the time limit and requeue the job; the requeued job
# runs the same command, and `--out` on a run directory resumes it (start-or-resume).
#
#   LOCUS_CONFIG=deploy/configs/default.textproto LOCUS_RUN_DIR=$HOME/runs/default \
#     sbatch --ntasks=4 --time=24:00:00 deploy/slurm/train.sbatch
#
# Environment (sbatch passes the submitting shell's):
#   LOCUS_RUN_DIR      the run directory (required)
#   LOCUS_CONFIG       the run's config (a new run needs it; a resume may change train and dist)
#   LOCUS_LEARNER      the locus-learner binary (default: the one on PATH)
#   LOCUS_MPIRUN_ARGS  more mpirun arguments (e.g. "--mca btl self,vader" on one node)
# The time-limit signal: --signal=B:TERM@300 sends SIGTERM to this script 5 minutes before the
# limit; it passes it to the ranks (rank 0 writes the checkpoint) and requeues the job.
#SBATCH --job-name=locus-train
#SBATCH --ntasks=2
#SBATCH --signal=B:TERM@300
#SBATCH --requeue
#SBATCH --open-mode=append
set -uo pipefail
run_dir=${LOCUS_RUN_DIR:?set LOCUS_RUN_DIR to the run directory}
learner=${LOCUS_LEARNER:-locus-learner}
args=(--serial --out "$run_dir")
if [ -n "${LOCUS_CONFIG:-}" ]; then args+=(--config "$LOCUS_CONFIG"); fi
as_root=()
if [ "$(id -u)" -eq 0 ]; then as_root=(--allow-run-as-root); fi
echo "locus: job ${SLURM_JOB_ID:-?} (restart ${SLURM_RESTART_COUNT:-0}) on ${SLURM_JOB_NODELIST:-?}:" \
     "${SLURM_NTASKS:-1} learner ranks, run directory $run_dir"
# Open MPI's mpirun takes its ranks and hosts from the Slurm allocation (one rank per task).
# shellcheck disable=SC2086  # LOCUS_MPIRUN_ARGS is a list of words
mpirun "${as_root[@]}" ${LOCUS_MPIRUN_ARGS:-} "$learner" "${args[@]}" &
child=$!
signalled=0
on_term() {
  signalled=1
  echo "locus: SIGTERM (the time limit is near): the ranks checkpoint and stop"
  kill -TERM "$child" 2>/dev/null || true
}
trap on_term TERM
rc=0
# `wait` returns early when the trap runs: wait again until the ranks are gone.
while :; do
  wait "$child"
  rc=$?
  kill -0 "$child" 2>/dev/null || break
done
if [ "$rc" -eq 0 ] && [ "$signalled" -eq 0 ]; then
  echo "locus: the run is done (or paused by --stop-after-updates)"
  exit 0
fi
if [ "$signalled" -eq 1 ]; then
  echo "locus: requeueing job $SLURM_JOB_ID: it resumes from the checkpoint"
  scontrol requeue "$SLURM_JOB_ID"
  exit 0
fi
echo "locus: the learner ranks failed (exit $rc); see $run_dir/learner.log" >&2
exit "$rc"
