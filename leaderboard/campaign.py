"""Train and score every leaderboard row on the benchmark track under one budget (issue #13).

    python leaderboard/campaign.py                         # all rows, 60 min each, 2 threads
    python leaderboard/campaign.py --rows yolo11n-seg maskrcnn-r50
    python leaderboard/campaign.py --rows edge-yolo-full-n --seeds 1   # seed 0 now, 1-2 later
    python leaderboard/campaign.py --minutes 5 --track mini --board /tmp/board --work /tmp/w
    python leaderboard/campaign.py --device cuda --half ...   # the GPU track: leaderboard/gpu/

Resumable: rerun the same command after an interruption; trained rows with the same budget are
reused, scored rows with the same training are not rescored. Rows and rules:
labglass_is/bench/campaign.py and docs/benchmark_track.md ("The campaign"). The board it writes
(default leaderboard/track_v1/) is rendered like leaderboard/ and checked with
`labglass leaderboard verify leaderboard/track_v1`.
"""

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from labglass_is.bench.campaign import ROW_NAMES, CampaignBudget, run_campaign
from labglass_is.errors import LabglassError

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", nargs="*", choices=ROW_NAMES, help="rows to run (default: all)")
    ap.add_argument("--track", default=CampaignBudget.track, choices=("v1", "mini"))
    ap.add_argument("--minutes", type=float, default=CampaignBudget.minutes)
    ap.add_argument("--imgsz", type=int, default=CampaignBudget.imgsz)
    ap.add_argument("--batch", type=int, default=CampaignBudget.batch)
    ap.add_argument("--threads", type=int, default=CampaignBudget.threads)
    ap.add_argument("--val-scenes", type=int, default=CampaignBudget.val_scenes)
    ap.add_argument("--device", default=CampaignBudget.device, help="cpu (default) or cuda[:N]")
    ap.add_argument("--half", action="store_true", help="score with fp16 inference (CUDA only)")
    ap.add_argument(
        "--seeds", type=int, default=None, help="only the first N seeds of each row (default: all)"
    )
    ap.add_argument("--board", type=Path, default=None, help="default leaderboard/track_<track>")
    ap.add_argument("--work", type=Path, default=Path("runs/campaign"))
    args = ap.parse_args()
    board = args.board or Path("leaderboard") / f"track_{args.track}"
    try:
        budget = replace(
            CampaignBudget(),
            track=args.track,
            minutes=args.minutes,
            imgsz=args.imgsz,
            batch=args.batch,
            threads=args.threads,
            val_scenes=args.val_scenes,
            device=args.device,
            half=args.half,
        )
        results = run_campaign(
            board, args.work, budget=budget, rows=args.rows, progress=True, max_seeds=args.seeds
        )
    except LabglassError as exc:
        sys.exit(f"campaign: error: {exc}")
    empty = []
    for r in results:
        what = "trained and scored" if r.retrained else ("scored" if r.rescored else "reused")
        print(f"{r.row.name}: {what} -> {r.record}")
        empty += r.empty_records()
    print(f"board: {board / 'README.md'}")
    if empty:
        names = ", ".join(p.stem for p in empty)
        sys.exit(
            f"campaign: error: {len(empty)} record(s) measure nothing (no prediction at the "
            f"score threshold; the budget did not train them): {names}"
        )
