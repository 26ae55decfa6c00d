#!/usr/bin/env bash
# Plots the estimator's training and validation MSE per epoch (the CSV that
# `locus-learner fit-estimator --out FILE` writes as FILE.estimator.csv), one line pair per
# variant in it (transfer and the comparisons), log scale, like the paper's loss curves.
# Usage: deploy/plot_estimator.sh FILE.estimator.csv [OUT.png]   (default: next to the CSV)
set -euo pipefail
csv="${1:?usage: plot_estimator.sh FILE.estimator.csv [OUT.png]}"
out="${2:-${csv%.csv}.png}"
[[ -f "$csv" ]] || { echo "plot_estimator.sh: no such file: $csv" >&2; exit 2; }
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
variants=$(tail -n +2 "$csv" | cut -d, -f1 | sort -u)
plot=""
color=0
for v in $variants; do  # one colour per variant: train solid, validation dashed
  color=$((color + 1))
  grep "^$v," "$csv" > "$tmp/$v.dat"
  plot+="'$tmp/$v.dat' using 2:3 with lines lc $color lw 2 title '$v train', '$tmp/$v.dat' using 2:4 with lines lc $color dt 2 lw 2 title '$v validation', "
done
gnuplot <<GP
set terminal pngcairo size 1200,600 noenhanced
set output '$out'
set datafile separator ','
set title 'Estimator: MSE of the source position (fraction of the area) per epoch'
set xlabel 'epoch'; set ylabel 'MSE'; set logscale y; set grid; set key outside right top
plot ${plot%, }
GP
echo "$out"
