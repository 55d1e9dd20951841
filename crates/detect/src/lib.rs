//! # vservo-detect: DETR detection and VOC evaluation (work in progress).
