set datafile separator ','
set terminal pngcairo noenhanced size 1400,900 font 'sans,10'
set output 'curves.png'
set grid
set multiplot layout 2,2 title 'training curves: greedy evaluations during training'
set xlabel 'training env steps'
set format x '%.1s%c'
set key bottom right
set title 'mean return'
set autoscale y
plot 'curve_1.csv' using 1:2 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using 1:2 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using 1:2 skip 1 with lines lw 2 title 'paper'
set title 'mean episode length'
set autoscale y
plot 'curve_1.csv' using 1:3 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using 1:3 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using 1:3 skip 1 with lines lw 2 title 'paper'
set title 'mean cost'
set autoscale y
plot 'curve_1.csv' using 1:4 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using 1:4 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using 1:4 skip 1 with lines lw 2 title 'paper'
set title 'mean success'
set yrange [0:1]
plot 'curve_1.csv' using 1:5 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using 1:5 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using 1:5 skip 1 with lines lw 2 title 'paper'
unset multiplot
