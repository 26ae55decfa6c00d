#!/usr/bin/env bash
# A training run on Slurm, in one of two layouts:
#
# - Serial learner ranks (LOCUS_ACTORS unset or 0): R data-parallel learner ranks, one Slurm task
#   each (`mpirun` inside the allocation), each stepping its share of the environments.
#
#     LOCUS_CONFIG=deploy/configs/default.textproto LOCUS_RUN_DIR=$HOME/runs/default \
#       sbatch --ntasks=4 --time=24:00:00 deploy/slurm/train.sbatch
#
# - Learner and actors (LOCUS_ACTORS=K): a Fast DDS discovery server and the learner on the
#   job's first node, and K actor tasks (one job step, `srun`) on the allocated nodes, over UDP
#   (the locus_udp profile). Ask for K + 1 tasks: the learner's and the actors'. With
#   LOCUS_LEARNER_RANKS=R the learner is R data-parallel ranks on the first node (rank 0 hears
#   the actors and shares each update out to the others): ask for K + R tasks.
#
#     LOCUS_ACTORS=31 LOCUS_CONFIG=... LOCUS_RUN_DIR=... \
#       sbatch --ntasks=32 --time=24:00:00 deploy/slurm/train.sbatch
#     LOCUS_ACTORS=28 LOCUS_LEARNER_RANKS=4 LOCUS_CONFIG=... LOCUS_RUN_DIR=... \
#       sbatch --ntasks=32 --time=24:00:00 deploy/slurm/train.sbatch
#
# Either way the learner checkpoints before the time limit and requeues the job; the requeued job
# runs the same command, and `--out` on a run directory resumes it (start-or-resume).
#
# Environment (sbatch passes the submitting shell's):
#   LOCUS_RUN_DIR      the run directory (required)
#   LOCUS_CONFIG       the run's config (a new run needs it; a resume may change train and dist)
#   LOCUS_LEARNER      the locus-learner binary (default: the one on PATH)
#   LOCUS_MPIRUN_ARGS  more mpirun arguments (e.g. "--mca btl self,vader" on one node)
#   LOCUS_ACTORS       actor tasks (default 0: serial learner ranks, no actors)
#   LOCUS_ACTOR        the locus-actor binary (default: the one on PATH)
#   LOCUS_ACTOR_ARGS   more locus-actor arguments (e.g. "--envs 16")
#   LOCUS_LEARNER_RANKS with actors: learner ranks on the first node (default 1)
#   LOCUS_LEARNER_ARGS more locus-learner arguments (e.g. "--min-actors 8")
#   LOCUS_DISCOVERY    the discovery server's IP:PORT (default: the first node's first address
#                      from `hostname -I`, port 11811 + the job id mod 1000)
#   LOCUS_DOMAIN       the DDS domain of the run (default: the job id mod 200)
#   LOCUS_RUN          the run's name, its DDS partition (default: the run directory's name)
# With actors, the discovery server's and the actors' output go beside the run directory, to
# RUN_DIR.discovery.log and RUN_DIR.actor-N.log.
# The time-limit signal: --signal=B:TERM@300 sends SIGTERM to this script 5 minutes before the
# limit; it passes it to the learner (it, or rank 0, writes the checkpoint), then stops the
# actors and the discovery server, and requeues the job.
#SBATCH --job-name=locus-train
#SBATCH --ntasks=2
#SBATCH --signal=B:TERM@300
#SBATCH --requeue
#SBATCH --open-mode=append
set -uo pipefail
run_dir=${LOCUS_RUN_DIR:?set LOCUS_RUN_DIR to the run directory}
run_dir=${run_dir%/}
learner=${LOCUS_LEARNER:-locus-learner}
actors=${LOCUS_ACTORS:-0}
if ! [[ "$actors" =~ ^[0-9]+$ ]]; then
  echo "locus: LOCUS_ACTORS='$actors' is not a number of actor tasks" >&2
  exit 2
fi
job=${SLURM_JOB_ID:-0}
config_args=()
if [ -n "${LOCUS_CONFIG:-}" ]; then config_args=(--config "$LOCUS_CONFIG"); fi
helpers=()  # the discovery server and the actors' step, stopped when the learner is done

stop_helpers() {
  [ ${#helpers[@]} -eq 0 ] && return
  kill -TERM "${helpers[@]}" 2>/dev/null || true  # srun passes SIGTERM on to the actor tasks
  for _ in $(seq 1 60); do
    alive=0
    for p in "${helpers[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ "$alive" -eq 0 ] && break
    sleep 0.5  # polling for the helpers to exit, with the 30 s deadline of this loop
  done
  kill -KILL "${helpers[@]}" 2>/dev/null || true
  wait "${helpers[@]}" 2>/dev/null || true
  helpers=()
}

if [ "$actors" -eq 0 ]; then
  as_root=()
  if [ "$(id -u)" -eq 0 ]; then as_root=(--allow-run-as-root); fi
  echo "locus: job $job (restart ${SLURM_RESTART_COUNT:-0}) on ${SLURM_JOB_NODELIST:-?}:" \
       "${SLURM_NTASKS:-1} learner ranks, run directory $run_dir"
  # Open MPI's mpirun takes its ranks and hosts from the Slurm allocation (one rank per task).
  # shellcheck disable=SC2086  # LOCUS_MPIRUN_ARGS is a list of words
  mpirun "${as_root[@]}" ${LOCUS_MPIRUN_ARGS:-} "$learner" --serial --out "$run_dir" \
    "${config_args[@]}" &
  child=$!
  stop_signal=USR1
else
  ranks=${LOCUS_LEARNER_RANKS:-1}
  if ! [[ "$ranks" =~ ^[1-9][0-9]*$ ]]; then
    echo "locus: LOCUS_LEARNER_RANKS='$ranks' is not a number of learner ranks (1 or more)" >&2
    exit 2
  fi
  if [ $((actors + ranks)) -gt "${SLURM_NTASKS:-1}" ]; then
    echo "locus: LOCUS_ACTORS=$actors needs $((actors + ranks)) tasks (the learner's ($ranks) and" \
         "the actors'); the job has ${SLURM_NTASKS:-1}: sbatch --ntasks=$((actors + ranks))" >&2
    exit 2
  fi
  actor=${LOCUS_ACTOR:-locus-actor}
  domain=${LOCUS_DOMAIN:-$((job % 200))}
  server=${LOCUS_DISCOVERY:-}
  if [ -z "$server" ]; then
    addr=$(hostname -I 2>/dev/null | awk '{print $1}')
    server="${addr:?no address from hostname -I: set LOCUS_DISCOVERY}:$((11811 + job % 1000))"
  fi
  echo "locus: job $job (restart ${SLURM_RESTART_COUNT:-0}) on ${SLURM_JOB_NODELIST:-?}: the" \
       "learner ($ranks ranks), $actors actor tasks, discovery server $server, domain $domain," \
       "run directory $run_dir"
  fast-discovery-server -i 0 -l "${server%:*}" -p "${server##*:}" > "$run_dir.discovery.log" 2>&1 &
  helpers+=($!)
  run_name=${LOCUS_RUN:-$(basename "$run_dir" | tr -c 'A-Za-z0-9._\n-' '_' | cut -c1-64)}
  dds=(--profile locus_udp --discovery-server "$server" --domain "$domain" --run "$run_name")
  # One task per actor, each on a CPU of its own; the learner keeps the task left over.
  # shellcheck disable=SC2086  # LOCUS_ACTOR_ARGS is a list of words
  srun --exact --ntasks="$actors" --kill-on-bad-exit=0 --output="$run_dir.actor-%t.log" \
    "$actor" "${dds[@]}" ${LOCUS_ACTOR_ARGS:-} &
  helpers+=($!)
  if [ "$ranks" -gt 1 ]; then
    as_root=()
    if [ "$(id -u)" -eq 0 ]; then as_root=(--allow-run-as-root); fi
    # The ranks on this node, started by mpirun itself (the actors' step holds the other tasks).
    # shellcheck disable=SC2086  # LOCUS_MPIRUN_ARGS and LOCUS_LEARNER_ARGS are lists of words
    mpirun "${as_root[@]}" -np "$ranks" --host "localhost:$ranks" ${LOCUS_MPIRUN_ARGS:-} \
      "$learner" --out "$run_dir" "${config_args[@]}" "${dds[@]}" ${LOCUS_LEARNER_ARGS:-} &
    child=$!
    stop_signal=USR1
  else
    # shellcheck disable=SC2086  # LOCUS_LEARNER_ARGS is a list of words
    "$learner" --out "$run_dir" "${config_args[@]}" "${dds[@]}" ${LOCUS_LEARNER_ARGS:-} &
    child=$!
    stop_signal=TERM
  fi
fi

signalled=0
on_term() {
  signalled=1
  echo "locus: SIGTERM (the time limit is near): the learner checkpoints and stops"
  # mpirun passes SIGUSR1 on to every rank at once (the learner stops on it as on SIGTERM); on
  # SIGTERM it would give the ranks one second (odls_base_sigkill_timeout) before killing them,
  # which a checkpoint on a slow file system can outlast.
  kill "-$stop_signal" "$child" 2>/dev/null || true
}
trap on_term TERM
rc=0
# `wait` returns early when the trap runs: wait again until the learner is gone.
while :; do
  wait "$child"
  rc=$?
  kill -0 "$child" 2>/dev/null || break
done
stop_helpers
if [ "$rc" -eq 0 ] && [ "$signalled" -eq 0 ]; then
  echo "locus: the run is done (or paused by --stop-after-updates)"
  exit 0
fi
if [ "$signalled" -eq 1 ]; then
  echo "locus: requeueing job $SLURM_JOB_ID: it resumes from the checkpoint"
  scontrol requeue "$SLURM_JOB_ID"
  exit 0
fi
echo "locus: the learner failed (exit $rc); see $run_dir/learner.log" >&2
exit "$rc"
