# No model: a square box around the gripper's position at the grasp; the segmenter finds the object in it.
_target_: md3d.data.curation.labelling.grounding.HintBoxGrounder
size: 0.3
