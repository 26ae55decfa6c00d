set datafile separator ','
set terminal pngcairo noenhanced size 1400,500 font 'sans,10'
set output 'estimator.png'
set grid
set multiplot layout 1,2 title 'estimator: mean squared error of the normalised source position'
set logscale y
set xlabel 'epoch'
set key top right
set title 'training loss'
plot 'estimator_curve.csv' using (strcol(1) eq 'enclosure_centroid' ? $2 : NaN):3 skip 1 with lines lw 2 title 'enclosure_centroid', '' using (strcol(1) eq 'mean_baseline' ? $2 : NaN):3 skip 1 with lines lw 2 title 'mean_baseline', '' using (strcol(1) eq 'policy_conv_trained_fc' ? $2 : NaN):3 skip 1 with lines lw 2 title 'policy_conv_trained_fc', '' using (strcol(1) eq 'random_frozen_trunk' ? $2 : NaN):3 skip 1 with lines lw 2 title 'random_frozen_trunk', '' using (strcol(1) eq 'scratch' ? $2 : NaN):3 skip 1 with lines lw 2 title 'scratch', '' using (strcol(1) eq 'scratch_on_centroid' ? $2 : NaN):3 skip 1 with lines lw 2 title 'scratch_on_centroid', '' using (strcol(1) eq 'transfer' ? $2 : NaN):3 skip 1 with lines lw 2 title 'transfer', '' using (strcol(1) eq 'transfer_on_centroid' ? $2 : NaN):3 skip 1 with lines lw 2 title 'transfer_on_centroid'
set title 'validation loss'
plot 'estimator_curve.csv' using (strcol(1) eq 'enclosure_centroid' ? $2 : NaN):4 skip 1 with lines lw 2 title 'enclosure_centroid', '' using (strcol(1) eq 'mean_baseline' ? $2 : NaN):4 skip 1 with lines lw 2 title 'mean_baseline', '' using (strcol(1) eq 'policy_conv_trained_fc' ? $2 : NaN):4 skip 1 with lines lw 2 title 'policy_conv_trained_fc', '' using (strcol(1) eq 'random_frozen_trunk' ? $2 : NaN):4 skip 1 with lines lw 2 title 'random_frozen_trunk', '' using (strcol(1) eq 'scratch' ? $2 : NaN):4 skip 1 with lines lw 2 title 'scratch', '' using (strcol(1) eq 'scratch_on_centroid' ? $2 : NaN):4 skip 1 with lines lw 2 title 'scratch_on_centroid', '' using (strcol(1) eq 'transfer' ? $2 : NaN):4 skip 1 with lines lw 2 title 'transfer', '' using (strcol(1) eq 'transfer_on_centroid' ? $2 : NaN):4 skip 1 with lines lw 2 title 'transfer_on_centroid'
unset multiplot
