"""Birth suppression (pfjax option, not in the released code), tuned on a separate split, inference only.

After a short f3 run the fresh detection queries still fire on objects a track already holds:
the decoder has not yet learned the MOTR-style suppression that f3's assignment teaches (fresh
queries are matched only to GT no track holds, PFTRACK.md §6). Each such duplicate is born as a
second track, a false positive every frame it lives. ``tracker.birth_suppression = r`` births no
fresh query within r metres (xy) of a same-class track living on this frame, nor of a
higher-scoring same-class candidate (``pfjax.tracker.life_cycle.suppressed_births``); 0 is the
released behaviour. This sweeps r on the tuning split (default /work/worlds/train_s1 val), picks
the best AMOTA (ties: the released 0), and reports it and 0 on the eval split (/work/worlds/val_s2 val).

    nice -n 19 python experiments/birth_suppression.py --checkpoint /work/runs/f3_ps4 --config ":record_threshold=0.3"

Writes experiments/results/birth_suppression.{json,md}.

Result (2026-12-14, 2-vCPU Xeon box, 2.5 min of evaluation), f3_ps4 (f3 150 steps from f1_ps4 step 2348), the command
above with ``--radii 0,1,2,4``: AMOTA 0.000 at every radius on the tuning split (boxes 12015 / 11151 /
9704 / 6286, IDS 185 / 177 / 169 / 105), so the tie goes to the released 0: the option removes
duplicates (39% -> 18% of the boxes at 2 m, experiments/track_precision.py) but the tracks that remain
are still mostly false. Kept off by default; BENCHMARKS.md "Session 9".
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record_threshold import tuned_sweep, tuning_parser  # noqa: E402


def main(argv=None):
    p = tuning_parser(__doc__)
    p.add_argument("--radii", default="0,1,2,3", help="birth_suppression grid (metres)")
    args = p.parse_args(argv)
    tuned_sweep(args, "birth_suppression", [float(x) for x in args.radii.split(",")], 0.0,
                "Birth suppression, tuned on a separate split (inference only)", "birth_suppression")
    return 0


if __name__ == "__main__":
    sys.exit(main())
