#!/usr/bin/env python3
"""Print the converged scale's gaps, DVS ablations, class-mean arms and W-Net rows from the committed
results/converged CSVs, the sweep tables of REPORT.md Section 4 and the dark-pair tables of each
committed results/converged_night*/, so that the report's numbers are read, not typed:
python scripts/report_converged_table.py (the per-run ledger: python -m rgbdvs.analysis.ledger results/converged)"""
from pathlib import Path

import pandas as pd

from rgbdvs.analysis.ablation import _class_iou
from rgbdvs.analysis.claims import seed_plan
from rgbdvs.analysis.stats import load_per_sample
from rgbdvs.constants import WNET_ARMS

base = "results/converged"
t = pd.read_csv(f"{base}/test_results.csv")
g = pd.read_csv(f"{base}/gaps.csv")
a = pd.read_csv(f"{base}/ablation.csv")
table1 = pd.read_csv(f"{base}/table1.csv")
per_sample = load_per_sample(Path(f"{base}/eval"))
pc = {}
for tag in t.apply(lambda r: f"{r.dataset[-1]}_{r.model}_seed{int(r.seed)}", axis=1):
    pc[tag] = pd.read_csv(f"{base}/eval/{tag}_per_class.csv").set_index("class")["iou_pooled"]


def mean(model, set_, col):
    return t[(t.model == model) & (t.dataset == f"test_{set_}")][col].mean()


def seeds(model, set_):
    return len(t[(t.model == model) & (t.dataset == f"test_{set_}")])


def cm(model, set_):
    return pd.concat([v for k, v in pc.items() if k.startswith(f"{set_}_{model}_")], axis=1).mean(axis=1)


def night_iou(model, set_, classes=("pole", "pedestrian", "vehicle")):
    """IoUs of ``classes`` pooled over the night test samples of each seed, then averaged over seeds."""
    night = per_sample[(per_sample.model == model) & (per_sample.set.astype(str) == set_)
                       & (per_sample.time_of_day == "night")].groupby("run_seed")
    return ", ".join(f(night.apply(_class_iou, c).mean()) for c in classes)


def gap(set_, metric, cond="all", value="all", a_="A1", b_="A0"):
    r = g[(g.set == set_) & (g.metric == metric) & (g.condition == cond) & (g.value == value) & (g.model_a == a_) & (g.model_b == b_)]
    if r.empty:
        return "—"
    return ci(r.iloc[0])


def num(x):
    """A signed number to 3 decimals with the report's minus sign."""
    return f"{x:+.3f}".replace("-", "−")


def ci(r):
    """A gap row as "difference [low, high]"."""
    return f"{num(r.difference)} [{num(r.ci_low)}, {num(r.ci_high)}]"


def estimate_ci(cell, quantity):
    """A dark-pair quantity of ``cell`` (rows indexed by quantity) as "estimate [low, high]"."""
    return f"{num(cell.at[quantity, 'estimate'])} [{num(cell.at[quantity, 'ci_low'])}, {num(cell.at[quantity, 'ci_high'])}]"


def cnr_header(first, mids, extra=()):
    """Print a markdown table's header: ``first``, a column a CNR quartile (its midpoint), then ``extra``."""
    columns = [first, *(f"CNR ≈ {m:.2g}" for m in mids), *extra]
    print("|" + "|".join(f" {c} " if c else " " for c in columns) + "|")
    print("|" + " --- |" * len(columns))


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
abl = lambda s, mode, metric='tm', model='A1': a[(a.set == s) & (a.metric == metric) & (a.subset == 'all') & (a["mode"] == mode) & (a.model == model)].change.mean()
abl3 = lambda s: " / ".join(num(abl(s, m)) for m in ("zero", "swap", "swap_matched"))
print(f"| DVS zeroed / another sample's / a matched sample's DVS: change in A1's TM | | | {abl3('A')} | {abl3('B')} |")
if Path(f"{base}/ablation_ci.csv").is_file():  # the same with a CI over A1's seeds, then the test samples
    aci = pd.read_csv(f"{base}/ablation_ci.csv")
    pick = lambda s, m, cond="all", value="all": aci[(aci.set == s) & (aci["mode"] == m) & (aci.metric == "tm")
                                                    & (aci.condition == cond) & (aci.value == value)].iloc[0]
    for cond, value in (("all", "all"), ("time_of_day", "night")):
        print(f"| A1's TM change, {value}: zeroed / matched swap [CI over seeds, then samples] | | | "
              + " | ".join(" / ".join(ci(pick(s, m, cond, value)) for m in ("zero", "swap_matched")) for s in "AB") + " |")

for s in "AB":  # the class-mean Dice arms, where their runs are committed
    if seeds("A0-classmean", s) and not seeds("A1-classmean", s):  # the A0 arm alone: no pair to compare yet
        print(f"(A0-classmean, set {s}: TM {f(mean('A0-classmean', s, 'tm'))}, joint IoU {f(mean('A0-classmean', s, 'iou'))}; "
              f"IoU pole, pedestrian, vehicle {cls('A0-classmean', s)}, at night {night_iou('A0-classmean', s)}; "
              f"class-mean IoU {f(cm('A0-classmean', s).mean())}; A1-classmean not committed yet)")
    if not seeds("A1-classmean", s):
        continue
    arm = a[(a.set == s) & (a.model == "A1-classmean")]
    for run_seed in sorted(arm.run_seed.unique()):  # its DVS ablation, per training: CIs over the test samples
        print(f"\nA1-classmean, set {s}, seed {run_seed}, DVS ablation (intact → ablated, change [95 % CI over test samples]):")
        print("| subset, ablation | TM | IoU pole | IoU pedestrian | IoU vehicle |")
        print("| --- | --- | --- | --- | --- |")
        one = arm[arm.run_seed == run_seed]
        for subset in ("all", "night"):
            for mode in one["mode"].unique():
                cells = one[(one.subset == subset) & (one["mode"] == mode)].set_index("metric")
                print(f"| {subset}, {mode} (n={cells.n_samples.iloc[0]}) | " + " | ".join(
                    f"{cells.at[m, 'intact']:.3f} → {cells.at[m, 'ablated']:.3f} ({num(cells.at[m, 'change'])} "
                    f"[{num(cells.at[m, 'ci_low'])}, {num(cells.at[m, 'ci_high'])}])"
                    for m in ("tm", "iou_pole", "iou_pedestrian", "iou_vehicle")) + " |")
    print(f"(A1-classmean, set {s}: TM {f(mean('A1-classmean', s, 'tm'))}, joint IoU {f(mean('A1-classmean', s, 'iou'))}; "
          f"IoU pole, pedestrian, vehicle {cls('A1-classmean', s)}, at night {night_iou('A1-classmean', s)}; "
          f"class-mean IoU {f(cm('A1-classmean', s).mean())}; "
          f"arm − A1, TM {gap(s, 'tm', a_='A1-classmean', b_='A1')}; IoU pole {gap(s, 'iou_pole', a_='A1-classmean', b_='A1')}, "
          f"pedestrian {gap(s, 'iou_pedestrian', a_='A1-classmean', b_='A1')}, vehicle {gap(s, 'iou_vehicle', a_='A1-classmean', b_='A1')})")
    if seeds("A0-classmean", s):  # the thin-object comparison: both models trained with the class-mean Dice
        pair = dict(a_="A1-classmean", b_="A0-classmean")
        print(f"(A0-classmean, set {s}: TM {f(mean('A0-classmean', s, 'tm'))}; IoU pole, pedestrian, vehicle "
              f"{cls('A0-classmean', s)}, at night {night_iou('A0-classmean', s)}; class-mean IoU "
              f"{f(cm('A0-classmean', s).mean())}; A1-classmean − A0-classmean, "
              f"TM {gap(s, 'tm', **pair)}, at night {gap(s, 'tm', 'time_of_day', 'night', **pair)}; IoU "
              + ", ".join(f"{c} {gap(s, 'iou_' + c, **pair)}" for c in ("pole", "pedestrian", "vehicle", "class_mean")) + ")")

for s, wnet in ((s, m) for s in "AB" for m in WNET_ARMS):  # each W-Net arm's first seed, where committed; FPS with its machine
    if not seeds(wnet, s):
        continue
    w = t[(t.model == wnet) & (t.dataset == f"test_{s}")].iloc[0]
    a1_fps = table1[(table1.model == "A1") & (table1.dataset == f"test_{s}")].iloc[0]  # one machine's cell
    print(f"({wnet}, set {s}, seed {int(w.seed)}: best epoch {int(w.best_epoch)}; TM {f(w.tm)}, depth MAE {f(w.mae)}, "
          f"joint IoU {f(w.iou)}; IoU pole, pedestrian, vehicle {cls(wnet, s)}; class-mean IoU {f(cm(wnet, s).mean())}; "
          f"A1 − {wnet}, TM {gap(s, 'tm', b_=wnet)}, at night {gap(s, 'tm', 'time_of_day', 'night', b_=wnet)}, "
          f"class-mean IoU {gap(s, 'iou_class_mean', b_=wnet)}; FPS {w.fps:.1f} on {w.fps_device} "
          f"(A1 {a1_fps.fps:.1f} on {a1_fps.fps_device}, {a1_fps.fps_runs} runs))")

# REPORT.md Section 4.1: A1 − A0 TM on the sweep set by RGB CNR quartile (moving ego), and at night by light level
label = {"carla": "carla", "carla_sigma": "carla σ = 0.03", "linear": "linear"}
for s in "AB":
    cells = pd.read_csv(f"{base}/sweep/{s}_gaps_snr.csv")
    snr = cells[(cells.metric == "tm") & (cells.ego == "moving")].sort_values("x_mid")
    seeds_ = snr[["seeds_a", "seeds_b"]].iloc[0]
    mids = snr[snr.dvs_model == "carla"].x_mid.tolist()
    print(f"\nset {s} sweep (A1 seeds {seeds_.seeds_a}, A0 seeds {seeds_.seeds_b}), moving ego, by CNR quartile:")
    cnr_header("DVS model, moving ego", mids)
    for model, rows in snr.groupby("dvs_model", sort=False):
        print(f"| {label[model]} | " + " | ".join(ci(r) for r in rows.itertuples()) + " |")
    night = pd.read_csv(f"{base}/sweep/{s}_gaps_night_light.csv")
    night = night[(night.metric == "tm") & (night.dvs_model == "carla")].sort_values("x_mid", ascending=False)
    print(f"set {s} at night, CARLA DVS, light 1 / ⅓ / ⅒: " + ", ".join(ci(r) for r in night.itertuples()))
    thin = cells[cells.metric.isin(["iou_pole", "iou_pedestrian", "iou_vehicle"])]
    print(f"set {s}: largest |IoU gap| of a thin class in any cell: {thin.difference.abs().max():.3f}")

# The power of the A1-vs-A0 claims now and the seeds per model they need (rgbdvs.analysis.claims.seed_plan)
plan = seed_plan(per_sample, planned_seeds=5)
count = lambda k: "> 100 000" if pd.isna(k) else f"{int(k)}"
pct = lambda x: "—" if pd.isna(x) else f"{100 * x:.0f} %"
print("\n| set, quantity | estimate | seeds A1 / A0 | seed SD A1 / A0 | Welch ± now | Welch ± at 5 seeds "
      "| power now | seeds for 80 % at the paper's gap |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for r in plan.itertuples():
    paper = "—" if pd.isna(r.paper_gap) else f"{count(r.seeds_for_power)} ({num(r.paper_gap)})"
    print(f"| {r.set}, {r.quantity} | {num(r.estimate)} | {r.seeds_a1} / {r.seeds_a0} | {r.sd_a1:.3f} / {r.sd_a0:.3f} "
          f"| {r.half_width_now:.3f} | {r.half_width_planned:.3f} | {pct(r.power_now)} | {paper} |")

# REPORT.md Section 4.2: A1's TM change with its DVS ablated on the sweep set (sweep_ablation rule), CARLA's DVS
for s in "AB":
    path = Path(f"{base}/sweep/{s}_dvs_ablation_snr.csv")
    if not path.is_file():
        continue
    cells = pd.read_csv(path)
    snr = cells[(cells.metric == "tm") & (cells.dvs_model == "carla")].sort_values("x_mid")
    mids = sorted(snr.x_mid.unique())
    print(f"\nset {s}, {int(snr.seeds.max())} A1 seeds: TM change, ablated − intact (CARLA DVS), by CNR quartile:")
    cnr_header("ablation, ego", mids)
    for (mode, ego), rows in snr.groupby(["mode", "ego"], sort=False):
        print(f"| {mode}, {ego} | " + " | ".join(ci(r) for r in rows.itertuples()) + " |")
    night = pd.read_csv(f"{base}/sweep/{s}_dvs_ablation_night_light.csv")
    night = night[night.metric == "tm"].sort_values("x_mid", ascending=False)
    for (mode, model), rows in night[night.dvs_model.isin(["carla", "linear"])].groupby(["mode", "dvs_model"], sort=False):
        print(f"set {s} at night, {mode}, {model} DVS, light 1 / ⅓ / ⅒: " + ", ".join(ci(r) for r in rows.itertuples()))

# REPORT.md Section 4.3: the class-mean A1 arm's per-class IoU change on the sweep set (sweep_class_ablation rule)
for s in "AB":
    path = Path(f"{base}/sweep/{s}_classmean_dvs_ablation.csv")
    if not path.is_file():
        continue
    table = pd.read_csv(path)
    for (run_seed, dvs), rows in table.groupby(["run_seed", "dvs_model"], sort=False):
        if dvs not in ("all", "carla", "linear"):
            continue
        print(f"\nset {s}, A1-classmean seed {run_seed}, {dvs} DVS: IoU intact, change zeroed / matched swap [CI]:")
        print("| condition (scenes) | " + " | ".join(("pole", "pedestrian", "vehicle")) + " |")
        print("| --- | --- | --- | --- |")
        for condition, cell in rows.groupby("condition", sort=False):
            cell = cell.set_index(["metric", "mode"])
            parts = []
            for c in ("pole", "pedestrian", "vehicle"):
                z, m = cell.loc[(f"iou_{c}", "zero")], cell.loc[(f"iou_{c}", "swap_matched")]
                parts.append(f"{z.intact:.3f}; {num(z.change)} / {num(m.change)} [{num(m.ci_low)}, {num(m.ci_high)}]")
            print(f"| {condition} ({int(cell.n_samples.iloc[0])}) | " + " | ".join(parts) + " |")

# REPORT.md Section 4.3: the class-mean arms' A1 − A0 gap on the sweep set (sweep_arms rule), once both are committed
for s in "AB":
    path = Path(f"{base}/sweep/{s}_arms_gaps_night_light.csv")
    if not path.is_file():
        continue
    night = pd.read_csv(path)
    snr = pd.read_csv(f"{base}/sweep/{s}_arms_gaps_snr.csv")
    snr = snr[(snr.dvs_model == "carla") & (snr.ego == "moving")]
    mids = sorted(snr.x_mid.unique())
    print(f"\nset {s} arms (A1-classmean − A0-classmean), CARLA DVS; the night columns pool moving and still ego:")
    cnr_header("", mids, ("night light 1", "⅓", "⅒"))
    for metric, label in (("tm", "TM"), ("iou_pole", "IoU pole"), ("iou_pedestrian", "IoU pedestrian"),
                          ("iou_vehicle", "IoU vehicle")):
        by_cnr = snr[snr.metric == metric].sort_values("x_mid")
        by_light = night[(night.metric == metric) & (night.dvs_model == "carla")].sort_values("x_mid", ascending=False)
        print(f"| {label}, moving ego | " + " | ".join(ci(r) for r in [*by_cnr.itertuples(), *by_light.itertuples()]) + " |")

# REPORT.md Section 4.4, "Trained in the dark": each darker-night scale whose dark_pair tables are committed
for scale_dir in sorted(Path("results").glob("converged_night*")):
    prefix = scale_dir / "sweep" / "A_dark_pair"
    if not Path(f"{prefix}_time_of_day.csv").is_file():
        continue
    from rgbdvs.analysis.dark_pair import by_condition

    light = pd.read_csv(f"{prefix}_night_light.csv")
    rows = by_condition(pd.read_csv(f"{prefix}_time_of_day.csv"), light[light.dvs_model == "all"])
    quantities = ("gap_today", "gap_dark", "gap_shift", "A0_shift", "A1_shift")
    print(f"\n{scale_dir.name}, set A, TM, all DVS models pooled [CI over the scenes]:")
    print("| condition (scenes) | gap today | gap dark | shift of the gap | A0: dark − today | A1: dark − today |")
    print("| --- | --- | --- | --- | --- | --- |")
    for condition, cell in rows.groupby("condition", sort=False):
        cell = cell.set_index("quantity")
        print(f"| {condition} ({int(cell.n_samples.iloc[0])}) | " + " | ".join(estimate_ci(cell, q) for q in quantities) + " |")

    noise = pd.read_csv(f"{prefix}_read_noise.csv").query("metric == 'tm'")
    print(f"\n{scale_dir.name}, set A, TM A1 − A0 at night by RGB read noise, all DVS models pooled [CI over the scenes]:")
    print("| night light | read noise (e⁻) | scenes | gap today | gap dark |")
    print("| --- | --- | --- | --- | --- |")
    for (light, level), cell in noise.groupby(["night_light", "x_bin"], sort=False):
        cell = cell.set_index("quantity")
        print(f"| {light} | {level:g} | {int(cell.n_samples.iloc[0])} | "
              + " | ".join(estimate_ci(cell, q) for q in ("gap_today", "gap_dark")) + " |")
