# YOLACT from the upstream checkout.
# Without `checkout` in its settings the adapter runs YOLACT through MMDetection 3.3.0 instead
# (configs/yolact; a checkpoint of `labglass bench train --adapter yolact`).
name: yolact
adapter: yolact
framework: yolact (PyTorch, upstream checkout)
upstream:
  repository: https://github.com/dbolya/yolact
  version: master (layers/output_utils.py postprocess API)
  config: yolact_base_config with a LabGlass-IS dataset entry (21 classes)
weights: weights/yolact_base_labglass.pth
settings:
  checkout: third_party/yolact
  config: yolact_base_config
  score_threshold: 0.0
  top_k: 100
  device: cpu
paper: {table: I, row: YOLACT}
