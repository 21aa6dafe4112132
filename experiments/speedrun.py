"""A speedrun probe: one recipe for a fixed wall-clock budget, then its metrics on an unseen world
(BENCHMARKS.md "Time to track": every change is scored at equal wall time, not equal steps, so a
change that slows the step pays for it). An f1 config trains from nothing and is scored as a
detector (mAP, NDS, and AP / centre error by range: experiments/range_errors.py); an f3 config trains
from ``--init`` (one fixed f1 checkpoint for every probe of a table) and is scored as a tracker (AMOTA).

    python experiments/speedrun.py runs/probe_base --config shipped_f1 --minutes 12 \
        --train worlds/easy_train --val worlds/easy_val
    python experiments/speedrun.py runs/probe_f3 --config speedrun_f3 --init runs/f1 --minutes 12 \
        --train worlds/easy_train --val worlds/easy_val

The budget counts from the start of training (worlds are made beforehand, the same for every
probe): ``--calibrate`` steps measure the step time (and compile), the schedule's length
(``total_steps``) is then set so that it ends at the budget, and training resumes to it (a stage
that overruns gets SIGINT and saves). Then ``pfjax track --task detection`` + ``pfjax eval`` on
``--val`` (split val). One JSON line per probe is appended to ``--table`` (default
RUNDIR/../speedrun.jsonl): config, minutes, steps, s/step, and mAP, NDS, per-class AP, AP by distance
threshold, TP errors and the by-range rows (f1) or AMOTA, AMOTP, RECALL, IDS, per-class AMOTA (f3).
A finished probe (RUNDIR/probe.json) is not rerun.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_pftrack as tp  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rundir", type=Path)
    p.add_argument("--config", required=True, help="an f1 config with overrides, e.g. 'shipped_f1:lr=2e-4'")
    p.add_argument("--minutes", type=float, default=12.0, help="training wall-clock budget (default 12)")
    p.add_argument("--train", type=Path, required=True, help="training world (split train)")
    p.add_argument("--val", type=Path, required=True, help="unseen evaluation world (split val)")
    p.add_argument("--calibrate", type=int, default=15, help="steps that measure the step time (default 15)")
    p.add_argument("--init", type=Path, default=None, help="f3 probes: the f1 run (or step) to start from")
    p.add_argument("--table", type=Path, default=None, help="JSON-lines table (default RUNDIR/../speedrun.jsonl)")
    args = p.parse_args(argv)
    run = args.rundir
    run.mkdir(parents=True, exist_ok=True)
    if (run / "probe.json").exists():
        print((run / "probe.json").read_text())
        return 0
    log = open(run / "stages.log", "a")
    from pfjax.configs import get_config
    stage = get_config(args.config).train.stage
    if stage != "f1" and args.init is None:
        raise SystemExit(f"speedrun: {args.config} is a {stage} config: give --init (an f1 run)")
    task = "detection" if stage == "f1" else "tracking"
    t0 = time.time()
    info = tp.train_stage(stage, run / stage, args.config, args.train, deadline=t0 + 60 * args.minutes,
                          calibrate=args.calibrate, min_steps=args.calibrate + 1, max_steps=10 ** 6, log=log,
                          init=args.init)
    out = run / f"{task}.json"
    code, m = tp.score(run / stage, args.val, task, out, log)
    if code:
        raise SystemExit(f"speedrun: track / eval failed (exit {code}); see {run / 'stages.log'}")
    row = dict(config=args.config, init=str(args.init) if args.init else None, minutes=args.minutes,
               steps=info["steps"], s_per_step=info["s_per_step"], first_step_s=info["first_step_s"],
               train_s=info["seconds"], last_loss=info["last_loss"])
    if task == "detection":
        from pfjax.eval.gt import Tables
        from pfjax.eval.validate import read_results
        from range_errors import range_report, vehicle_report
        row.update(mAP=round(m["mean_ap"], 4), NDS=round(m["nd_score"], 4),
                   class_ap={k: round(v, 3) for k, v in m["mean_dist_aps"].items()},
                   ap_by_threshold={th: round(sum(d[th] for d in m["label_aps"].values()) / len(m["label_aps"]), 4)
                                    for th in next(iter(m["label_aps"].values()))},
                   tp_errors={k: round(float(v), 3) for k, v in m["tp_errors"].items()},
                   by_range=range_report(Tables(args.val, tp.V), read_results(out), "val"),
                   vehicle_ap={c: {th: round(v, 4) for th, v in m["label_aps"][c].items()} for c in ("car", "truck", "bus")},
                   vehicles=vehicle_report(Tables(args.val, tp.V), read_results(out), "val"))
    else:
        row.update(AMOTA=round(m["amota"], 4), AMOTP=round(m["amotp"], 3), RECALL=round(m["recall"], 4),
                   IDS=m["ids"], class_amota={k: round(v, 3) for k, v in m["label_metrics"]["amota"].items()})
    (run / "probe.json").write_text(json.dumps(row, indent=1) + "\n")
    table = args.table or run.parent / "speedrun.jsonl"
    with open(table, "a") as f:
        f.write(json.dumps(dict(run=run.name, **row)) + "\n")
    print(json.dumps(row, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
