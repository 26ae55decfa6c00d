#!/usr/bin/env python3
"""The curriculum row at equal budget (600k env steps): the all-on runs (first curriculum stage)
against the same config without train.curriculum (the SPEC problem from the start), both
evaluated on the SPEC problem at S = 1e9, checkpoints 100-149, 1000 boards per scenario."""
import csv, os
here = os.path.dirname(os.path.abspath(__file__))
ep = os.path.join(here, '..', 'epochs')  # docs/runs/epochs
rows = list(csv.DictReader(open(os.path.join(ep, 'evals.csv')))) + list(csv.DictReader(open(os.path.join(here, 'evals.csv'))))
print('| run | seed | SPEC reachable | unreachable | absent | reachable time-outs / wrong flags (per 1000, mean) | stage-1 reachable |')
print('|---|---|---|---|---|---|---|')
for run, label, seed in [('e4s1', 'curriculum (stage 1)', 1), ('e4s2', 'curriculum (stage 1)', 2),
                         ('nocurr6_s1', 'no curriculum (SPEC problem)', 1), ('nocurr6_s2', 'no curriculum (SPEC problem)', 2)]:
    ev = [r for r in rows if r['run'] == run]
    def m(prob, sc, key='success', scale=100):
        v = [float(r[key]) for r in ev if r['problem'] == prob and r['scenario'] == sc]
        return scale * sum(v) / len(v) if v else float('nan')
    wrong = [float(r['wrong_unreachable']) + float(r['wrong_absent']) for r in ev if r['problem'] == 'spec' and r['scenario'] == 'reachable']
    print('| %s | %d | %.1f%% | %.1f%% | %.1f%% | %.0f / %.0f | %.1f%% |' % (label, seed, m('spec', 'reachable'), m('spec', 'unreachable'), m('spec', 'absent'),
          m('spec', 'reachable', 'timeouts', 1), sum(wrong) / len(wrong) if wrong else float('nan'), m('stage1', 'reachable')))
