# Numbers REPORTED IN THE PAPER, as printed — never measured by this project.
#
# Paper: "From Transparent Labware Segmentation to Collision Avoidance: A Real-Time Edge-Aware
# Perception Pipeline" (LabGlass-IS, 640x480 RealSense D435i frames, 21 categories).
# They are on the real LabGlass-IS test split (not public) and the authors' hardware, so they are
# rendered in their own table, apart from the measured rows, and never mixed with them.
#
# Transcription: every cell of Tables I and II below is copied from the project's transcription
# of the paper (../shared/spec/paper_tables.md, "as printed"); a cell the paper leaves empty is
# null ("–" on the leaderboard). Units as printed: the "Params" column of Table I is labelled M
# but very likely holds checkpoint sizes in MB (docs/authors_code.md §1.8: 17.18 ≈ an FP16
# checkpoint of the 8.78 M-parameter model; 2.85 % = 17.18 / 603.69). "Time (ms)" is the paper's
# per-image time on the authors' GPU; FPS is the paper's own column, not recomputed.
source: "the paper's Table I (comparison on the test set) and Table II (ablation), as printed (../shared/spec/paper_tables.md)"
caveats:
  - "Reported rows are on the real LabGlass-IS test split and the authors' hardware; not comparable to the measured rows."
  - "Params (as printed) is the paper's column; it is likely checkpoint size in MB, not a parameter count (docs/authors_code.md §1.8)."
  - "Slender = glass rods and droppers (the paper's definition)."
table_I:
  hardware: "the authors' GPU (as stated in the paper)"
  columns: [BF, slender_BF, mAP50, mAP75, mAP50_95, fps, ms, params_as_printed]
  rows:
    - {model: "SOLO", BF: 50.06, slender_BF: 56.23, mAP50: 71.80, mAP75: 42.10, mAP50_95: 42.90, fps: 9.82, ms: 101.80, params_as_printed: 276.21}
    - {model: "YOLO+FastSAM", BF: 78.87, slender_BF: 67.69, mAP50: 68.20, mAP75: 55.60, mAP50_95: 52.10, fps: 6.25, ms: 160.10, params_as_printed: 144.06}
    - {model: "YOLACT", BF: 89.93, slender_BF: 88.73, mAP50: 95.54, mAP75: 80.72, mAP50_95: 68.60, fps: 43.50, ms: 22.99, params_as_printed: 190.35}
    - {model: "YOLACT++", BF: 89.74, slender_BF: 89.49, mAP50: 88.61, mAP75: 84.53, mAP50_95: 77.38, fps: 39.08, ms: 25.59, params_as_printed: 196.44}
    - {model: "PointRend", BF: 88.91, slender_BF: 88.91, mAP50: 98.03, mAP75: 92.32, mAP50_95: 84.35, fps: 50.00, ms: 20.02, params_as_printed: 603.69}
    - {model: "Ours (edge-aware YOLOv5-Seg)", BF: 97.80, slender_BF: 98.21, mAP50: 98.30, mAP75: 92.90, mAP50_95: 82.20, fps: 140.85, ms: 7.10, params_as_printed: 17.18}
table_II:
  note: "YOLOv5-Seg base, modules added in turn; mIoU as printed (presumably the authors' optimistic instance-mean mIoU, docs/authors_code.md §4)"
  columns: [BF, mAP50, mAP50_95, mIoU_reference]
  rows:
    - {model: "Baseline", BF: 96.67, mAP50: 98.1, mAP50_95: 81.3, mIoU_reference: 88.95}
    - {model: "+SimAM", BF: 97.58, mAP50: 98.1, mAP50_95: 81.2, mIoU_reference: 88.98}
    - {model: "+P2", BF: 97.60, mAP50: 98.0, mAP50_95: 81.6, mIoU_reference: 89.06}
    - {model: "+P2+edge", BF: 97.71, mAP50: 98.0, mAP50_95: 81.8, mIoU_reference: 89.20}
    - {model: "Ours (full)", BF: 97.80, mAP50: 98.3, mAP50_95: 82.2, mIoU_reference: 89.33}
