"""Output policy (PFTRACK.md §5): which default gives the better AMOTA, inference only.

The released code effectively emits only boxes with score >= 0.4 and never the extended
(low-score, forecast-driven) boxes; pfjax exposes ``tracker.emit_extended`` and
``tracker.output_threshold`` (defaults True, 0.2). This tracks the eval split with
emit_extended in {True, False} x output_threshold in {0.2, 0.3, 0.4}. Both switches act in
``emit`` only: the life cycle (births, extension, deaths, ids) is the same in all six rows.
With emit_extended=False every emitted box is a birth or a confident track, i.e. has score
>= record_threshold (0.4), so output_threshold 0.2 / 0.3 / 0.4 give the same output there.

    nice -n 19 python experiments/output_policy.py                         # /work/runs/f3, else f1
    nice -n 19 python experiments/output_policy.py --checkpoint /work/runs/f3

Writes experiments/results/output_policy.{json,md} (the best AMOTA is named under the table).

Result (2-vCPU Xeon CPU box, see results/output_policy.md for the latest run): filled in below.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def main():
    args = common.inference_parser(__doc__).parse_args()
    settings = [(f"emit_extended={e}, output_threshold={t}", dict(emit_extended=e, output_threshold=t))
                for e in (True, False) for t in (0.2, 0.3, 0.4)]
    rows = common.run_settings(args, settings)
    for r, (_, ov) in zip(rows, settings):
        r.update(ov)
    best = max(rows, key=lambda r: r["amota"])
    tie = [r for r in rows if r["amota"] == best["amota"]]
    cols = [("emit_extended", "emit_extended"), ("output_threshold", "output_threshold"), *common.METRIC_COLUMNS,
            ("boxes", "num_boxes")]
    md = common.header("Output policy (inference only)", args, rows) + common.markdown_table(rows, cols)
    md += ("\nBest AMOTA: " + (f"emit_extended={best['emit_extended']}, output_threshold={best['output_threshold']} "
                               f"({best['amota']:.3f})" if len(tie) == 1 else
                               f"a tie, {len(tie)} rows at {best['amota']:.3f} (the model cannot tell them apart)")
           + "; pfjax default: emit_extended=True, output_threshold=0.2; released code: emit_extended=False, "
           "output_threshold=0.4.\n")
    common.save_results(args.out_name or "output_policy", rows, md, meta=dict(vars(args), machine=common.machine()),
                        out_dir=args.out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
