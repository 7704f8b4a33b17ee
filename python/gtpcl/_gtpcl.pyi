"""Type stubs of the Rust extension gtpcl._gtpcl."""

from os import PathLike
from typing import Literal, Optional, Sequence, TypedDict, Union

import numpy as np
import numpy.typing as npt

IouMode = Literal["exact", "raster"]
F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

class ImageScore(TypedDict):
    correct: bool
    first_match_rank: Optional[int]
    top1_best_iou: float
    predictions: int
    ground_truth: int

class BatchScore(TypedDict):
    images: int
    top1_accuracy: float
    topk_accuracy: list[float]
    no_grasp: float
    per_image: list[ImageScore]

class SampleDict(TypedDict):
    id: str
    object_id: Optional[str]
    rgb: Optional[npt.NDArray[np.uint8]]
    depth: Optional[F32]
    rects: F64

def iou(a: F64, b: F64, iou_mode: IouMode = "exact") -> float:
    """IoU of two rectangles (4, 2)."""

def iou_pairs(a: F64, b: F64, iou_mode: IouMode = "exact") -> F64:
    """IoU of a[i] with b[i], (N, 4, 2) each -> (N,)."""

def iou_matrix(a: F64, b: F64, iou_mode: IouMode = "exact") -> F64:
    """IoU of every a[i] (N, 4, 2) with every b[j] (M, 4, 2) -> (N, M)."""

def grasp_to_rect(grasps: F64) -> F64:
    """Grasp rows (K, 5|6) -> rectangles (K, 4, 2)."""

def rect_to_grasp(rects: F64) -> F64:
    """Rectangles (K, 4, 2) -> grasp rows (K, 6), quality 1."""

def evaluate_image(
    predictions: F64,
    ground_truth: F64,
    iou_threshold: float = 0.25,
    angle_threshold_deg: float = 30.0,
    top_k: int = 5,
    iou_mode: IouMode = "exact",
) -> ImageScore:
    """Rectangle metric of one image: grasp rows (K, 5|6) best first vs rectangles (M, 4, 2)."""

def evaluate(
    predictions: Sequence[F64],
    ground_truth: Sequence[F64],
    iou_threshold: float = 0.25,
    angle_threshold_deg: float = 30.0,
    top_k: int = 5,
    iou_mode: IouMode = "exact",
) -> BatchScore:
    """Rectangle metric over a batch of images."""

def detect_grasps(
    quality: F32,
    cos: F32,
    sin: F32,
    width: F32,
    max_grasps: int = 5,
    threshold: float = 0.2,
    min_distance: int = 20,
) -> F64:
    """Maps (H, W) float32 -> grasp rows (K, 6), best first."""

def make_targets(rects: F64, size: int = 224) -> F32:
    """Rectangles (M, 4, 2) -> targets (4, size, size): quality, cos 2θ, sin 2θ, width / 150."""

def encode_rgb_png(rgb: npt.NDArray[np.uint8]) -> bytes:
    """RGB (H, W, 3) uint8 -> PNG bytes."""

def encode_depth_png(depth: F32, scale: float = 0.001) -> bytes:
    """Depth (H, W) float32 metres -> 16-bit PNG in units of `scale` metres."""

class Dataset:
    """A grasp dataset folder (Cornell, Jacquard, ivalab, REGRAD, CBRGD), samples sorted by id."""

    def __init__(self, path: Union[str, PathLike[str]]) -> None: ...
    def __len__(self) -> int: ...
    @property
    def format(self) -> str: ...
    @property
    def ids(self) -> list[str]: ...
    @property
    def object_ids(self) -> list[Optional[str]]: ...
    def load(self, key: Union[int, str]) -> SampleDict: ...
