# The paper's finger detector: ultralytics YOLO fine-tuned on gripper fingers, from a local weights file.
# ultralytics is optional (it needs torchvision): pip install ultralytics.
_target_: md3d.data.curation.labelling.gripper.YoloFingerDetector
weights: ???
conf: 0.25
imgsz: 640
device: cpu
finger_classes: null
