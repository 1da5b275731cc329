# SOLOv2 through MMDetection 3.3.0 (the real framework, on mmcv-lite: SOLO calls no compiled op).
name: solo
adapter: solo
framework: mmdet 3.3.0
upstream:
  repository: https://github.com/open-mmlab/mmdetection
  version: v3.3.0
  config: configs/solov2/solov2_r50_fpn_ms-3x_coco.py (num_classes set to 21)
# resolved inside the installed mmdet wheel (mmdet/.mim/configs); a checkpoint of
# `labglass bench train --adapter solo` records the config it was built from, so it is optional
model_config: solov2/solov2_r50_fpn_ms-3x_coco.py
weights: weights/solov2_r50_labglass.pth
settings: {device: cpu, score_thr: 0.0}
paper: {table: I, row: SOLO}
notes:
  - "The paper does not say SOLO or SOLOv2; the adapter takes either (same output structure)."
  - "Train: labglass bench train --adapter solo --data train.json --images images/ (random init: no pretrained backbone can be downloaded here)."
  - "Install: pip install --no-deps mmengine==0.10.7 mmcv-lite==2.1.0 && pip install 'labglass_is[baselines]'"
