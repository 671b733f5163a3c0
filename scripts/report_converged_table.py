#!/usr/bin/env python3
"""Print the rows of REPORT.md §7's converged table from the committed results/converged CSVs,
so that the report's numbers are read, not typed:  python scripts/report_converged_table.py"""
import pandas as pd

base = "results/converged"
t = pd.read_csv(f"{base}/test_results.csv")
g = pd.read_csv(f"{base}/gaps.csv")
a = pd.read_csv(f"{base}/ablation.csv")
pc = {}
for tag in t.apply(lambda r: f"{r.dataset[-1]}_{r.model}_seed{int(r.seed)}", axis=1):
    pc[tag] = pd.read_csv(f"{base}/eval/{tag}_per_class.csv").set_index("class")["iou_pooled"]


def mean(model, set_, col):
    return t[(t.model == model) & (t.dataset == f"test_{set_}")][col].mean()


def seeds(model, set_):
    return len(t[(t.model == model) & (t.dataset == f"test_{set_}")])


def cm(model, set_):
    return pd.concat([v for k, v in pc.items() if k.startswith(f"{set_}_{model}_")], axis=1).mean(axis=1)


def gap(set_, metric, cond="all", value="all", a_="A1", b_="A0"):
    r = g[(g.set == set_) & (g.metric == metric) & (g.condition == cond) & (g.value == value) & (g.model_a == a_) & (g.model_b == b_)]
    if r.empty:
        return "—"
    r = r.iloc[0]
    return f"{r.difference:+.3f} [{r.ci_low:+.3f}, {r.ci_high:+.3f}]".replace("-", "−")


f = lambda x: f"{x:.3f}"
print(f"| 200 test samples per set; seeds A0 {seeds('A0','A')} / {seeds('A0','B')}, A1 {seeds('A1','A')} / {seeds('A1','B')} | A0 (A / B) | A1 (A / B) | A1 − A0, set A [95 % CI] | A1 − A0, set B |")
print("| --- | --- | --- | --- | --- |")
for label, col, metric in (("test TM", "tm", "tm"), ("depth MAE", "mae", "mae"), ("joint IoU", "iou", "iou")):
    print(f"| {label} | {f(mean('A0','A',col))} / {f(mean('A0','B',col))} | {f(mean('A1','A',col))} / {f(mean('A1','B',col))} | {gap('A',metric)} | {gap('B',metric)} |")
print(f"| class-mean IoU | {f(cm('A0','A').mean())} / {f(cm('A0','B').mean())} | {f(cm('A1','A').mean())} / {f(cm('A1','B').mean())} | {gap('A','iou_class_mean')} | {gap('B','iou_class_mean')} |")
print(f"| TM gap at night | | | {gap('A','tm','time_of_day','night')} | {gap('B','tm','time_of_day','night')} |")
for s in "AB":
    day = [g[(g.set == s) & (g.metric == 'tm') & (g.condition == 'time_of_day') & (g.value == v) & (g.model_a == 'A1') & (g.model_b == 'A0')].difference.iloc[0] for v in ('morning', 'noon', 'evening')]
    print(f"(set {s}: TM gap by day, morning / noon / evening: {' / '.join(f'{x:+.3f}' for x in day)})")
cls = lambda m, s: ", ".join(f(cm(m, s)[c]) for c in ("pole", "pedestrian", "vehicle"))
print(f"| IoU pole, pedestrian, vehicle | {cls('A0','A')} / {cls('A0','B')} | {cls('A1','A')} / {cls('A1','B')} | vehicle {gap('A','iou_vehicle')} | vehicle {gap('B','iou_vehicle')} |")
abl = lambda s, mode: a[(a.set == s) & (a.metric == 'tm') & (a.subset == 'all') & (a["mode"] == mode)].change.mean()
print(f"| DVS zeroed / another sample's DVS: change in A1's TM | | | {abl('A','zero'):+.3f} / {abl('A','swap'):+.3f} | {abl('B','zero'):+.3f} / {abl('B','swap'):+.3f} |")
