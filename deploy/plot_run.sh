#!/usr/bin/env bash
# Plots a training run's evaluation curves: mean return, episode length, cost and success rate
# against training env steps, overall and per scenario, from RUN_DIR/eval.csv (written by
# locus-learner; columns in docs/TRAINING.md). Writes RUN_DIR/curves.png. Needs gnuplot
# (deploy/install-deps.sh installs gnuplot-nox).
# Usage: deploy/plot_run.sh RUN_DIR [OUT.png]
set -euo pipefail
if [[ $# -lt 1 || ! -f "$1/eval.csv" ]]; then
  echo "usage: $0 RUN_DIR [OUT.png]   (RUN_DIR must hold eval.csv)" >&2
  exit 2
fi
run="$1"
out="${2:-$run/curves.png}"
if ! command -v gnuplot >/dev/null; then
  echo "$0: gnuplot is not installed (run deploy/install-deps.sh)" >&2
  exit 2
fi
rows=$(($(wc -l <"$run/eval.csv") - 1))
if [[ $rows -lt 1 ]]; then
  echo "$0: $run/eval.csv has no evaluation rows yet" >&2
  exit 2
fi
title=$(basename "$(cd "$run" && pwd)")
gnuplot <<GP
set datafile separator ','
set terminal pngcairo noenhanced size 1400,1000 font 'sans,10'
set output '$out'
set key autotitle columnheader bottom right
set grid
set xlabel 'training env steps'
set format x '%.1s%c'
set multiplot layout 2,2 title 'locus run $title: greedy evaluation ($rows evaluations)'
do for [panel=1:4] {
  col = panel + 3          # overall: return, length, cost, success are columns 4..7
  set title word("return length cost success", panel)
  set ylabel word("mean_return mean_steps mean_agent_moves fraction", panel)
  if (panel == 4) { set yrange [0:1] } else { set autoscale y }
  plot '$run/eval.csv' using 2:col with linespoints lw 2 pt 7 ps 0.5 title 'overall', \
       '' using 2:(column(col + 5)) with lines lw 1.5 title 'reachable', \
       '' using 2:(column(col + 10)) with lines lw 1.5 title 'unreachable', \
       '' using 2:(column(col + 15)) with lines lw 1.5 title 'absent'
}
unset multiplot
GP
echo "$out"
