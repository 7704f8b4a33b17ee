"""A small client of ``gtpcl serve``: numpy images in, grasps (and poses) out."""

from __future__ import annotations

import base64
import json
import urllib.error
import urllib.request
from typing import Any, Optional, Sequence

import numpy as np

from ._gtpcl import encode_depth_png, encode_rgb_png


class ServiceError(RuntimeError):
    """The service answered with an error status; ``status`` and ``message`` say why."""

    def __init__(self, status: int, message: str, field: Optional[str] = None):
        super().__init__(f"HTTP {status}: {message}")
        self.status = status
        self.message = message
        self.field = field


class Client:
    """Talks to a running ``gtpcl serve`` at ``url`` (``http://host:port``); ``token`` is
    sent as ``Authorization: Bearer …`` (required by a service bound beyond loopback)."""

    def __init__(self, url: str = "http://127.0.0.1:8080", token: Optional[str] = None, timeout: float = 60.0):
        self.url = url.rstrip("/")
        self.token = token
        self.timeout = timeout

    def _call(self, method: str, path: str, body: Optional[dict] = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", f"Bearer {self.token}")
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                return json.loads(r.read())
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                err = json.loads(raw)
                raise ServiceError(e.code, err.get("error", raw.decode(errors="replace")), err.get("field")) from None
            except ValueError:
                raise ServiceError(e.code, raw.decode(errors="replace")) from None

    def health(self) -> dict:
        """``GET /healthz``."""
        return self._call("GET", "/healthz")

    def model(self) -> dict:
        """``GET /v1/model``: the loaded model's card (network, modality, input size)."""
        return self._call("GET", "/v1/model")

    def grasps(
        self,
        rgb: Optional[np.ndarray] = None,
        depth: Optional[np.ndarray] = None,
        *,
        depth_scale: float = 0.001,
        intrinsics: Optional[dict] = None,
        extrinsics: Optional[Any] = None,
        grasps: int = 5,
        crop: Optional[dict] = None,
        approach_distance: Optional[float] = None,
        max_opening_mm: Optional[float] = None,
    ) -> dict:
        """``POST /v1/grasps``. ``rgb``: ``(H, W, 3)`` uint8; ``depth``: ``(H, W)`` float
        metres (NaN or 0: no reading), sent as a 16-bit PNG in units of ``depth_scale``
        metres. ``intrinsics`` (``{"fx", "fy", "cx", "cy"}``) adds camera-frame poses,
        ``extrinsics`` (a 4×4 camera-to-base matrix or ``{"position", "quaternion"}``)
        poses in the robot's base frame; ``max_opening_mm`` narrows wider grasps to the
        gripper's range (with intrinsics and depth). Returns the service's JSON answer; its
        ``grasps`` are best first."""
        body: dict = {"grasps": int(grasps)}
        if rgb is not None:
            a = np.ascontiguousarray(rgb, dtype=np.uint8)
            body["rgb"] = base64.b64encode(encode_rgb_png(a)).decode()
        if depth is not None:
            d = np.ascontiguousarray(depth, dtype=np.float32)
            body["depth"] = base64.b64encode(encode_depth_png(d, depth_scale)).decode()
            body["depth_scale"] = depth_scale
        if intrinsics is not None:
            body["intrinsics"] = intrinsics
        if extrinsics is not None:
            body["extrinsics"] = np.asarray(extrinsics).tolist() if isinstance(extrinsics, (np.ndarray, list)) else extrinsics
        if crop is not None:
            body["crop"] = crop
        if approach_distance is not None:
            body["approach_distance"] = approach_distance
        if max_opening_mm is not None:
            body["max_opening_mm"] = max_opening_mm
        return self._call("POST", "/v1/grasps", body)

    @staticmethod
    def grasp_rows(answer: dict) -> np.ndarray:
        """The answer's grasps as rows ``(K, 6)`` ``[x, y, angle, opening, jaw, quality]``.

        The service names the fields with their units (``x_px``, ``angle_rad``, …); answers of
        older servers, without the units, read as well.
        """
        keys = ("x_px", "y_px", "angle_rad", "opening_px", "jaw_px", "quality")

        def field(g: dict, k: str) -> float:
            return g[k] if k in g else g[k.rsplit("_", 1)[0]]

        rows: Sequence = [[field(g, k) for k in keys] for g in answer["grasps"]]
        return np.asarray(rows, dtype=np.float64).reshape(-1, 6)
