"""gtpcl for Python: GT-PCL's grasp geometry, rectangle metric, map post-processing,
dataset loaders and target maps (from the Rust crates, numpy in and out), and a client of
the `gtpcl serve` HTTP service.

Grasp rows are ``[x, y, angle, opening, jaw, quality]`` (pixels; radians, counter-clockwise
on screen); rectangles are ``(4, 2)`` corner arrays, the first edge along the opening.
"""

from ._gtpcl import (
    Dataset,
    detect_grasps,
    encode_depth_png,
    encode_rgb_png,
    evaluate,
    evaluate_image,
    grasp_to_rect,
    iou,
    iou_matrix,
    iou_pairs,
    make_targets,
    rect_to_grasp,
)
from .client import Client, ServiceError

__all__ = [
    "Client",
    "Dataset",
    "ServiceError",
    "detect_grasps",
    "encode_depth_png",
    "encode_rgb_png",
    "evaluate",
    "evaluate_image",
    "grasp_to_rect",
    "iou",
    "iou_matrix",
    "iou_pairs",
    "make_targets",
    "rect_to_grasp",
]
