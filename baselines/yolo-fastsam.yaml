# The paper's YOLO+FastSAM baseline, protocol of havishamy/yolo_3D val.py
# (docs/authors_code.md §6.14).
name: yolo-fastsam
adapter: yolo-fastsam
framework: ultralytics 8.4
upstream:
  repository: https://github.com/havishamy/yolo_3D (val.py) + https://github.com/CASIA-IVA-Lab/FastSAM
  version: "ultralytics 8.4.x FastSAM port; FastSAM-x weights (YOLOv8x-seg architecture)"
  config: YOLO11n-seg fine-tuned on LabGlass-IS as the box prompter, FastSAM-x zero-shot
weights: weights/yolo11n-seg-labglass.pt     # the YOLO box detector
settings:
  fastsam_weights: weights/FastSAM-x.pt
  yolo_conf: 0.3
  yolo_imgsz: 640
  fastsam_imgsz: 640
  fastsam_conf: 0.4
  fastsam_iou: 0.9
  device: cpu
paper: {table: I, row: YOLO+FastSAM}
notes:
  - "One FastSAM mask per YOLO box (the first mask of a single-box prompt); class and score from YOLO."
