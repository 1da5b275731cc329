"""Whole-process ``labglass eval`` against the COCO tools on the official COCO-100 fixture.

Each row is a fresh process (imports included) scoring the fixture's segm results; the figure
is the median wall time of ``--repeat`` runs, next to the AP digits each printed, so a speed-up
that moved a digit shows. ``labglass eval`` computes more than the others (segm and bbox mAP, BF,
slender BF, mIoU and the score sweep), the COCO tools segm mAP only.

Run: python benchmarks/bench_eval.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIXTURE = ROOT.parent / "shared" / "fixtures" / "coco_val2014_100"
GT = FIXTURE / "instances_val2014_100.json"
RESULTS = FIXTURE / "instances_val2014_fakesegm100_results.json"

_TOOL = """
import contextlib, io, sys
tool, gt_path, res_path = sys.argv[1:4]
with contextlib.redirect_stdout(io.StringIO()):
    if tool == "faster_coco_eval":
        from faster_coco_eval import COCO, COCOeval_faster as COCOeval
    else:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    gt = COCO(gt_path)
    dt = gt.loadRes(res_path)
    ev = COCOeval(gt, dt, "segm")
    ev.evaluate(); ev.accumulate(); ev.summarize()
print(repr(float(ev.stats[0])), repr(float(ev.stats[1])), repr(float(ev.stats[2])))
"""


def _run(cmd: list[str], env: dict[str, str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{cmd[:4]} failed: {proc.stderr[-2000:]}")
    return wall, proc.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    rows: list[tuple[str, float, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "eval.json"
        for name, engine in (("labglass eval", None), ("labglass eval (pycocotools)", "pyc")):
            e = dict(env)
            if engine:
                e["LABGLASS_MAP_ENGINE"] = "pycocotools"
            cmd = [sys.executable, "-m", "labglass_is", "eval", "--gt", str(GT)]
            cmd += ["--pred", str(RESULTS), "--quiet", "--report", str(report)]
            times = []
            for _ in range(args.repeat):
                wall, _ = _run(cmd, e)
                times.append(wall)
            s = json.loads(report.read_text())["coco"]["segm"]["stats"]
            digits = f"{s['AP']!r} {s['AP50']!r} {s['AP75']!r}"
            rows.append((name, statistics.median(times), digits))
        for tool in ("faster_coco_eval", "pycocotools"):
            cmd = [sys.executable, "-c", _TOOL, tool, str(GT), str(RESULTS)]
            times, out = [], ""
            for _ in range(args.repeat):
                wall, out = _run(cmd, env)
                times.append(wall)
            rows.append((tool, statistics.median(times), out.strip()))
    base = {name: t for name, t, _ in rows}
    print(f"COCO-100 segm, whole process, median of {args.repeat}; AP AP50 AP75 as printed")
    for name, t, digits in rows:
        ratio = t / base["faster_coco_eval"]
        print(f"  {name:30s} {t:6.2f} s  {ratio:5.2f}x faster-coco-eval  {digits}")
    print(f"  labglass eval / pycocotools: {base['labglass eval'] / base['pycocotools']:.2f}x")


if __name__ == "__main__":
    main()
