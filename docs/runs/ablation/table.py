#!/usr/bin/env python3
"""The ablation rows of docs/NOTEBOOK.md from curve.csv, evals.csv and each run's train.csv.
Baseline rows (4 epochs, seeds 1 and 2) come from docs/runs/epochs/ (the same config and seeds)."""
import csv, os, sys
here = os.path.dirname(os.path.abspath(__file__))
ep = os.path.join(here, '..', 'epochs')  # docs/runs/epochs

def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))

curve = rows(os.path.join(ep, 'curve.csv')) + rows(os.path.join(here, 'curve.csv'))
evals = rows(os.path.join(ep, 'evals.csv')) + rows(os.path.join(here, 'evals.csv'))
def train_csv(run):
    p = os.path.join(here, run, 'train.csv')
    if not os.path.exists(p):
        p = os.path.join(here, 'train_%s.csv' % run)
    if not os.path.exists(p):
        p = os.path.join(ep, 'train_%s.csv' % run)
    return rows(p)

names = {'e4s1': ('default (all on)', 1), 'e4s2': ('default (all on)', 2)}
for v, label in [('nobelief', 'without the belief'), ('noflags', 'without the flags and the clock'),
                 ('nocrit', 'without the critic state channels'), ('noobs', 'without the observation options')]:
    names['%s_s1' % v] = (label, 1)
    names['%s_s2' % v] = (label, 2)
runs = [r for r in names if any(c['run'] == r for c in curve)]
marks = [10, 30, 50, 60, 80, 100, 120, 140, 149]
print('| run | seed | reachable success at updates ' + ', '.join(map(str, marks)) +
      ' | first >= 95% | mean of the 15 checkpoints | mean, update 100 on | last six on 1000 boards: reachable (unreachable, absent) | SPEC problem, last six: reachable / unreachable / absent | approx-KL, clip (50-149) |')
print('|---|---|---|---|---|---|---|---|---|')
summary = {}
for r in runs:
    c = {int(x['update']): float(x['success']) for x in curve if x['run'] == r}
    tenth = [u for u in sorted(c) if u % 10 == 0 or u == 149]
    tenth = [u for u in tenth if u <= 149]
    at = ', '.join('%.1f' % (100 * c[u]) if u in c else '-' for u in marks)
    first = next((u for u in sorted(c) if c[u] >= 0.95), None)
    m15 = [c[u] for u in tenth]
    m100 = [c[u] for u in tenth if u >= 100]
    ev = [x for x in evals if x['run'] == r]
    def mean(prob, sc):
        v = [float(x['success']) for x in ev if x['problem'] == prob and x['scenario'] == sc]
        return 100 * sum(v) / len(v) if v else float('nan')
    tr = [x for x in train_csv(r) if 50 <= int(x['update']) <= 149]
    kl = sum(float(x['approx_kl']) for x in tr) / len(tr)
    clip = sum(float(x['clip_fraction']) for x in tr) / len(tr)
    label, seed = names[r]
    print('| %s | %d | %s | %s | %.1f%% | %.1f%% | %.1f%% (%.1f%%, %.1f%%) | %.1f / %.1f / %.1f | %.4f, %.3f |' % (
        label, seed, at, first, 100 * sum(m15) / len(m15), 100 * sum(m100) / len(m100),
        mean('stage1', 'reachable'), mean('stage1', 'unreachable'), mean('stage1', 'absent'),
        mean('spec', 'reachable'), mean('spec', 'unreachable'), mean('spec', 'absent'), kl, clip))
    summary.setdefault(label, []).append((sum(m15) / len(m15), sum(m100) / len(m100), mean('stage1', 'reachable'),
                                          mean('spec', 'reachable'), mean('spec', 'unreachable'), mean('spec', 'absent')))
print()
print('| setting | mean of the 15 checkpoints (2 seeds) | mean, update 100 on | stage 1, last six, reachable | SPEC, last six: reachable / unreachable / absent |')
print('|---|---|---|---|---|')
for label, v in summary.items():
    n = len(v)
    a = [sum(x[i] for x in v) / n for i in range(6)]
    print('| %s (%d seeds) | %.1f%% | %.1f%% | %.1f%% | %.1f / %.1f / %.1f |' % (label, n, 100 * a[0], 100 * a[1], a[2], a[3], a[4], a[5]))
