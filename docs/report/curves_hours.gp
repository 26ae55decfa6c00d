set datafile separator ','
set terminal pngcairo noenhanced size 1400,900 font 'sans,10'
set output 'curves_hours.png'
set grid
set multiplot layout 2,2 title 'training curves against the training wall time'
set xlabel 'training wall time (hours)'
set key bottom right
set title 'mean return'
set autoscale y
plot 'curve_1.csv' using ($6 < 0 ? NaN : $6):2 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using ($6 < 0 ? NaN : $6):2 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using ($6 < 0 ? NaN : $6):2 skip 1 with lines lw 2 title 'paper'
set title 'mean episode length'
set autoscale y
plot 'curve_1.csv' using ($6 < 0 ? NaN : $6):3 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using ($6 < 0 ? NaN : $6):3 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using ($6 < 0 ? NaN : $6):3 skip 1 with lines lw 2 title 'paper'
set title 'mean cost'
set autoscale y
plot 'curve_1.csv' using ($6 < 0 ? NaN : $6):4 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using ($6 < 0 ? NaN : $6):4 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using ($6 < 0 ? NaN : $6):4 skip 1 with lines lw 2 title 'paper'
set title 'mean success'
set yrange [0:1]
plot 'curve_1.csv' using ($6 < 0 ? NaN : $6):5 skip 1 with lines lw 2 title 'default', 'curve_2.csv' using ($6 < 0 ? NaN : $6):5 skip 1 with lines lw 2 title 'default-seed2', 'curve_3.csv' using ($6 < 0 ? NaN : $6):5 skip 1 with lines lw 2 title 'paper'
unset multiplot
