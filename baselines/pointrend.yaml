# PointRend (Mask R-CNN R50-FPN + point head) through detectron2.
# The adapter also runs it through MMDetection 3.3.0 (configs/point_rend, on mmcv-lite with the
# torchvision stand-ins for nms and RoIAlign) when the model config is an mmdet .py or a checkpoint
# of `labglass bench train --adapter pointrend`; this file describes the detectron2 route.
name: pointrend
adapter: pointrend
framework: detectron2 v0.6
upstream:
  repository: https://github.com/facebookresearch/detectron2 (projects/PointRend)
  version: v0.6
  config: projects/PointRend/configs/InstanceSegmentation/pointrend_rcnn_R_50_FPN_3x_coco.yaml (NUM_CLASSES 21)
model_config: third_party/detectron2/projects/PointRend/configs/InstanceSegmentation/pointrend_rcnn_R_50_FPN_3x_labglass.yaml
weights: weights/pointrend_r50_labglass.pth
settings: {device: cpu, score_thresh: 0.05}
paper: {table: I, row: PointRend}
