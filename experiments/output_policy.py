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

Result, 2026-12-17, AMD EPYC 2-vCPU CPU box, alone, 14 min wall: f3_sh step 450 (BENCHMARKS.md
"Session 10": f3 450 steps, fp_tracks=8, lr 5e-5, from f1_sh) at record_threshold 0.3:

    python experiments/output_policy.py --checkpoint /work/runs/f3_sh/checkpoints/450 --config ":record_threshold=0.3" --dataroot /work/worlds/val_s2

| emit_extended | output_threshold | extended_score | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes |
|---|---|---|---|---|---|---|---|---|
| True | 0.200 | current | 0.000 | 1.967 | 0.056 | 0.000 | 271 | 21806 |
| True | 0.300 | current | 0.000 | 1.970 | 0.054 | 0.000 | 245 | 21028 |
| True | 0.400 | current | 0.000 | 1.976 | 0.045 | 0.000 | 228 | 15275 |
| False | 0.200 | current | 0.000 | 1.970 | 0.054 | 0.000 | 245 | 21028 |
| False | 0.300 | current | 0.000 | 1.970 | 0.054 | 0.000 | 245 | 21028 |
| False | 0.400 | current | 0.000 | 1.976 | 0.045 | 0.000 | 228 | 15275 |
| True | 0.200 | last | 0.000 | 1.967 | 0.056 | 0.000 | 271 | 21813 |
| True | 0.400 | last | 0.000 | 1.976 | 0.045 | 0.000 | 228 | 15310 |

No winner: AMOTA is 0 in every row. Only 778 of the 21806 boxes (3.6%) are extended ones
(emit_extended=False removes just those), so here the output policy cannot be what keeps AMOTA
at 0. (2026-12-13, the f1 detector f1_q150 step 1389: also 0 in every row.)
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
