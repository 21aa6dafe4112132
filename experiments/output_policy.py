"""Output policy (PFTRACK.md §5): which default gives the better AMOTA, inference only.

The released code effectively emits only boxes with score >= 0.4 and never the extended
(low-score, forecast-driven) boxes; pfjax exposes ``tracker.emit_extended`` and
``tracker.output_threshold`` (defaults True, 0.2). This tracks the eval split with
emit_extended in {True, False} x output_threshold in {0.2, 0.3, 0.4}, plus two rows with
``tracker.extended_score="last"`` (an extended track keeps its last confident score instead of
its own low score this frame; the protocol ranks each track by the mean score of its boxes, so
this decides where extended tracks rank). The switches act in ``emit`` and in the score an
extended track carries only: the life cycle (births, extension, deaths, ids) is the same in
all rows. With emit_extended=False every emitted box is a birth or a confident track, i.e. has
score >= record_threshold (0.4), so output_threshold 0.2 / 0.3 / 0.4 give the same output there.

    nice -n 19 python experiments/output_policy.py                         # /work/runs/f3_q500, else f1_q500
    nice -n 19 python experiments/output_policy.py --checkpoint /work/runs/f3_q500

Writes experiments/results/output_policy.{json,md} (the best AMOTA is named under the table).

Result, 2026-12-13, 2-vCPU Intel Xeon CPU box (shared with a training run), 5.5 min wall: the stage-f1
DETECTOR at step 1389 (/work/runs/f1_q150 step 1389, the first recipe: 150 queries, no auxiliary head) with record_threshold lowered to 0.3
(its scores never reach 0.4, see extension_sweep.py), so here the emit_extended=False rows are
equal for output_threshold <= 0.3 and the 0.4 rows are empty:

    nice -n 19 python experiments/output_policy.py --checkpoint /work/runs/f1_q150/checkpoints/1389 --config "f1:aux_2d=False,num_queries=150,multiview_pe=False,record_threshold=0.3"

| emit_extended | output_threshold | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes |
|---|---|---|---|---|---|---|---|
| True | 0.200 | 0.000 | 1.990 | 0.029 | 0.000 | 139 | 18029 |
| True | 0.300 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 5334 |
| True | 0.400 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 0 |
| False | 0.200 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 5334 |
| False | 0.300 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 5334 |
| False | 0.400 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 0 |

No winner: AMOTA is 0 in every row (f1 is a detector, not a tracker). Answer the §5 question with
the rerun on /work/runs/f3_q500.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def main():
    args = common.inference_parser(__doc__).parse_args()
    settings = [(f"emit_extended={e}, output_threshold={t}", dict(emit_extended=e, output_threshold=t))
                for e in (True, False) for t in (0.2, 0.3, 0.4)]
    settings += [(f"emit_extended=True, output_threshold={t}, extended_score=last",
                  dict(emit_extended=True, output_threshold=t, extended_score="last")) for t in (0.2, 0.4)]
    rows = common.run_settings(args, settings)
    for r, (_, ov) in zip(rows, settings):
        r.update(dict(extended_score="current"), **ov)
    best = max(rows, key=lambda r: r["amota"])
    tie = [r for r in rows if r["amota"] == best["amota"]]
    cols = [("emit_extended", "emit_extended"), ("output_threshold", "output_threshold"),
            ("extended_score", "extended_score"), *common.METRIC_COLUMNS,
            ("boxes", "num_boxes")]
    md = common.header("Output policy (inference only)", args, rows) + common.markdown_table(rows, cols)
    md += ("\nBest AMOTA: " + (f"emit_extended={best['emit_extended']}, output_threshold={best['output_threshold']} "
                               f"({best['amota']:.3f})" if len(tie) == 1 else
                               f"a tie, {len(tie)} rows at {best['amota']:.3f} (the model cannot tell them apart)")
           + "; pfjax default: emit_extended=True, output_threshold=0.2, extended_score=current; released code: "
           "emit_extended=False, output_threshold=0.4.\n")
    common.save_results(args.out_name or "output_policy", rows, md, meta=dict(vars(args), machine=common.machine()),
                        out_dir=args.out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
