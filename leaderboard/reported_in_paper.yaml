# Numbers REPORTED IN THE PAPER, as printed — never measured by this project.
#
# Paper: "From Transparent Labware Segmentation to Collision Avoidance: A Real-Time Edge-Aware
# Perception Pipeline" (LabGlass-IS, 640x480 RealSense D435i frames, 21 categories).
# They are on the real LabGlass-IS test split (not public) and the authors' hardware, so they are
# rendered in their own table, apart from the measured rows, and never mixed with them.
#
# Transcription status: only the values that this project's sources state are filled in (the
# project's reading of the paper, docs/authors_code.md §1.8 and §4). Every other
# cell is null ("–" on the leaderboard) until someone transcribes it from the paper's Table I/II;
# do not fill a cell from memory. Units as printed: the "Params" column of Table I is labelled M
# but very likely holds checkpoint sizes in MB (docs/authors_code.md §1.8: 17.18 ≈ an FP16
# checkpoint of the 8.78 M-parameter model; 2.85 % = 17.18 / 603.69).
source: "the paper's Table I (comparison) and Table II (ablation), as read in the project's spec"
caveats:
  - "Reported rows are on the real LabGlass-IS test split and the authors' hardware; not comparable to the measured rows."
  - "Params (as printed) is the paper's column; it is likely checkpoint size in MB, not a parameter count (docs/authors_code.md §1.8)."
table_I:
  hardware: "as stated in the paper"
  columns: [BF, slender_BF, mAP50, mAP75, mAP50_95, fps, ms, params_as_printed]
  rows:
    # ms 7.1: end-to-end latency on an RTX 4090 as quoted in the project's issue 6 from the paper
    - {model: "Ours (edge-aware YOLOv5-Seg)", BF: null, slender_BF: null, mAP50: null, mAP75: null, mAP50_95: null, fps: null, ms: 7.1, params_as_printed: 17.18}
    - {model: "SOLO", BF: null, slender_BF: null, mAP50: null, mAP75: null, mAP50_95: null, fps: null, ms: null, params_as_printed: 276}
    - {model: "YOLACT", BF: null, slender_BF: null, mAP50: null, mAP75: null, mAP50_95: null, fps: null, ms: null, params_as_printed: 190}
    - {model: "PointRend", BF: null, slender_BF: null, mAP50: null, mAP75: null, mAP50_95: null, fps: null, ms: null, params_as_printed: 603.69}
    - {model: "YOLACT++", BF: null, slender_BF: null, mAP50: null, mAP75: null, mAP50_95: null, fps: null, ms: null, params_as_printed: null}
    - {model: "YOLO+FastSAM", BF: null, slender_BF: null, mAP50: null, mAP75: null, mAP50_95: null, fps: null, ms: null, params_as_printed: null}
table_II:
  note: "mIoU column spans 88.95-89.33 across the ablation rows (docs/authors_code.md §4: presumably the authors' optimistic instance-mean mIoU); per-row values not transcribed"
  miou_range: [88.95, 89.33]
  rows:
    - {model: "Baseline", BF: null, mAP50: null, mAP50_95: null, mIoU: null}
    - {model: "+SimAM", BF: null, mAP50: null, mAP50_95: null, mIoU: null}
    - {model: "+P2", BF: null, mAP50: null, mAP50_95: null, mIoU: null}
    - {model: "+P2+Edge", BF: null, mAP50: null, mAP50_95: null, mIoU: null}
    - {model: "Ours (full)", BF: null, mAP50: null, mAP50_95: null, mIoU: null}
