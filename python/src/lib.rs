//! `gtpcl._gtpcl`: the engine-free parts of gtpcl for Python, numpy in and out — the
//! rotated-rectangle IoU (exact and lattice-counted), the rectangle metric per image and
//! over a batch, quality / angle / width maps → grasps, the dataset loaders (Cornell,
//! Jacquard, ivalab crops, REGRAD, CBRGD) and the training target maps, and PNG encoding
//! for the HTTP client (`gtpcl.Client`, in Python).
//!
//! Conventions (SPEC §1): a grasp row is `[x, y, angle, opening, jaw, quality]` (pixels,
//! radians counter-clockwise on screen; `quality` optional on input, 1 if left out); a
//! rectangle is its four corners `(4, 2)` as `[x, y]`, the first edge along the opening.
//! Errors are `ValueError`s naming the argument, file or line at fault.

use gtpcl_data::formats::{Labels, LoadOptions, ScanOptions};
use gtpcl_data::image::{DepthImage, RgbImage};
use gtpcl_grasp::metric::{evaluate_image as score, MetricConfig, MetricSummary};
use gtpcl_grasp::postprocess::{detect_grasps as detect, GraspMaps, PostprocessConfig};
use gtpcl_grasp::{iou as rect_iou, Grasp, GraspRect, IouMode};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::path::PathBuf;

fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

fn mode(m: &str) -> PyResult<IouMode> {
    match m {
        "exact" => Ok(IouMode::Exact),
        "raster" => Ok(IouMode::Raster),
        _ => Err(value_error(format!("iou_mode `{m}`: expected \"exact\" or \"raster\""))),
    }
}

fn finite(what: &str, v: &[f64]) -> PyResult<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(value_error(format!("{what}: value {i} is {} (finite values needed)", v[i]))),
        None => Ok(()),
    }
}

/// `(N, 4, 2)` corners → rectangles.
fn rects_of(what: &str, a: &PyReadonlyArray3<f64>) -> PyResult<Vec<GraspRect>> {
    let s = a.shape();
    if s[1] != 4 || s[2] != 2 {
        return Err(value_error(format!("{what}: shape {s:?}, expected (N, 4, 2) corners")));
    }
    let v = a.as_array();
    let flat: Vec<f64> = v.iter().copied().collect();
    finite(what, &flat)?;
    Ok(flat.chunks_exact(8).map(corners).collect())
}

/// Eight values `x0 y0 … x3 y3` → a rectangle.
fn corners(c: &[f64]) -> GraspRect {
    GraspRect { corners: [[c[0], c[1]], [c[2], c[3]], [c[4], c[5]], [c[6], c[7]]] }
}

fn rect_of(what: &str, a: &PyReadonlyArray2<f64>) -> PyResult<GraspRect> {
    let s = a.shape();
    if s != [4, 2] {
        return Err(value_error(format!("{what}: shape {s:?}, expected (4, 2) corners")));
    }
    let c: Vec<f64> = a.as_array().iter().copied().collect();
    finite(what, &c)?;
    Ok(corners(&c))
}

/// `(K, 5)` or `(K, 6)` rows → grasps (best first).
fn grasps_of(what: &str, a: &PyReadonlyArray2<f64>) -> PyResult<Vec<Grasp>> {
    let s = a.shape();
    if s[0] > 0 && s[1] != 5 && s[1] != 6 {
        return Err(value_error(format!(
            "{what}: shape {s:?}, expected (K, 5) or (K, 6) rows [x, y, angle, opening, jaw, quality]"
        )));
    }
    let v = a.as_array();
    let mut out = Vec::with_capacity(s[0]);
    for (k, row) in v.rows().into_iter().enumerate() {
        let r: Vec<f64> = row.iter().copied().collect();
        finite(&format!("{what} row {k}"), &r)?;
        if r[3] <= 0.0 || r[4] <= 0.0 {
            return Err(value_error(format!("{what} row {k}: opening and jaw must be positive")));
        }
        out.push(Grasp {
            x: r[0],
            y: r[1],
            angle: r[2],
            opening: r[3],
            jaw: r[4],
            quality: r.get(5).copied().unwrap_or(1.0),
        });
    }
    Ok(out)
}

fn grasps_array<'py>(py: Python<'py>, gs: &[Grasp]) -> Bound<'py, PyArray2<f64>> {
    let mut a = Array2::<f64>::zeros((gs.len(), 6));
    for (k, g) in gs.iter().enumerate() {
        for (j, v) in [g.x, g.y, g.angle, g.opening, g.jaw, g.quality].into_iter().enumerate() {
            a[[k, j]] = v;
        }
    }
    a.into_pyarray(py)
}

fn rects_array<'py>(py: Python<'py>, rs: &[GraspRect]) -> Bound<'py, PyArray3<f64>> {
    let mut a = Array3::<f64>::zeros((rs.len(), 4, 2));
    for (k, r) in rs.iter().enumerate() {
        for (i, p) in r.corners.iter().enumerate() {
            a[[k, i, 0]] = p[0];
            a[[k, i, 1]] = p[1];
        }
    }
    a.into_pyarray(py)
}

fn metric(
    iou_threshold: f64,
    angle_threshold_deg: f64,
    top_k: usize,
    iou_mode: &str,
) -> PyResult<MetricConfig> {
    let m = MetricConfig { iou_threshold, angle_threshold_deg, iou_mode: mode(iou_mode)?, top_k };
    m.validate().map_err(|e| value_error(e.to_string()))?;
    Ok(m)
}

/// IoU of two rectangles `(4, 2)`.
#[pyfunction]
#[pyo3(signature = (a, b, iou_mode = "exact"))]
fn iou(a: PyReadonlyArray2<f64>, b: PyReadonlyArray2<f64>, iou_mode: &str) -> PyResult<f64> {
    Ok(rect_iou(&rect_of("a", &a)?, &rect_of("b", &b)?, mode(iou_mode)?))
}

/// IoU of each pair `a[i]`, `b[i]` of two `(N, 4, 2)` stacks → `(N,)`.
#[pyfunction]
#[pyo3(signature = (a, b, iou_mode = "exact"))]
fn iou_pairs<'py>(
    py: Python<'py>,
    a: PyReadonlyArray3<f64>,
    b: PyReadonlyArray3<f64>,
    iou_mode: &str,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (ra, rb, m) = (rects_of("a", &a)?, rects_of("b", &b)?, mode(iou_mode)?);
    if ra.len() != rb.len() {
        return Err(value_error(format!(
            "a has {} rectangles, b {}: pairs need the same count",
            ra.len(),
            rb.len()
        )));
    }
    let v: Vec<f64> = py.allow_threads(|| ra.iter().zip(&rb).map(|(x, y)| rect_iou(x, y, m)).collect());
    Ok(Array1::from(v).into_pyarray(py))
}

/// IoU of every `a[i]` with every `b[j]` → `(N, M)`.
#[pyfunction]
#[pyo3(signature = (a, b, iou_mode = "exact"))]
fn iou_matrix<'py>(
    py: Python<'py>,
    a: PyReadonlyArray3<f64>,
    b: PyReadonlyArray3<f64>,
    iou_mode: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (ra, rb, m) = (rects_of("a", &a)?, rects_of("b", &b)?, mode(iou_mode)?);
    let v: Vec<f64> =
        py.allow_threads(|| ra.iter().flat_map(|x| rb.iter().map(move |y| rect_iou(x, y, m))).collect());
    Ok(Array2::from_shape_vec((ra.len(), rb.len()), v).expect("N × M values").into_pyarray(py))
}

/// Grasp rows `(K, 5|6)` → their rectangles `(K, 4, 2)`.
#[pyfunction]
fn grasp_to_rect<'py>(py: Python<'py>, grasps: PyReadonlyArray2<f64>) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let rs: Vec<GraspRect> = grasps_of("grasps", &grasps)?.iter().map(Grasp::to_rect).collect();
    Ok(rects_array(py, &rs))
}

/// Rectangles `(K, 4, 2)` → grasp rows `(K, 6)` (quality 1).
#[pyfunction]
fn rect_to_grasp<'py>(py: Python<'py>, rects: PyReadonlyArray3<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let gs: Vec<Grasp> = rects_of("rects", &rects)?.iter().map(GraspRect::to_grasp).collect();
    Ok(grasps_array(py, &gs))
}

fn image_dict<'py>(py: Python<'py>, r: &gtpcl_grasp::metric::ImageResult) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("correct", r.top1())?;
    d.set_item("first_match_rank", r.first_match_rank)?;
    d.set_item("top1_best_iou", r.top1_best_iou)?;
    d.set_item("predictions", r.predictions)?;
    d.set_item("ground_truth", r.ground_truth)?;
    Ok(d)
}

/// The rectangle metric of one image: predicted grasp rows `(K, 5|6)` (best first)
/// against every labelled rectangle `(M, 4, 2)`. A prediction matches a label when the
/// angle difference is below `angle_threshold_deg` and the IoU above `iou_threshold`.
#[pyfunction]
#[pyo3(signature = (predictions, ground_truth, iou_threshold = 0.25, angle_threshold_deg = 30.0, top_k = 5, iou_mode = "exact"))]
fn evaluate_image<'py>(
    py: Python<'py>,
    predictions: PyReadonlyArray2<f64>,
    ground_truth: PyReadonlyArray3<f64>,
    iou_threshold: f64,
    angle_threshold_deg: f64,
    top_k: usize,
    iou_mode: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let m = metric(iou_threshold, angle_threshold_deg, top_k, iou_mode)?;
    let r = score(&grasps_of("predictions", &predictions)?, &rects_of("ground_truth", &ground_truth)?, &m);
    image_dict(py, &r)
}

/// The rectangle metric over a batch: `predictions[i]` (grasp rows) against
/// `ground_truth[i]` (rectangles) for every image; top-1 … top-k accuracy, the share of
/// images with no prediction, and each image's result.
#[pyfunction]
#[pyo3(signature = (predictions, ground_truth, iou_threshold = 0.25, angle_threshold_deg = 30.0, top_k = 5, iou_mode = "exact"))]
fn evaluate<'py>(
    py: Python<'py>,
    predictions: Vec<PyReadonlyArray2<f64>>,
    ground_truth: Vec<PyReadonlyArray3<f64>>,
    iou_threshold: f64,
    angle_threshold_deg: f64,
    top_k: usize,
    iou_mode: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let m = metric(iou_threshold, angle_threshold_deg, top_k, iou_mode)?;
    if predictions.len() != ground_truth.len() {
        return Err(value_error(format!(
            "{} prediction arrays for {} ground-truth arrays: one of each per image",
            predictions.len(),
            ground_truth.len()
        )));
    }
    let mut inputs = Vec::with_capacity(predictions.len());
    for (i, (p, g)) in predictions.iter().zip(&ground_truth).enumerate() {
        inputs
            .push((grasps_of(&format!("predictions[{i}]"), p)?, rects_of(&format!("ground_truth[{i}]"), g)?));
    }
    let results: Vec<_> = py.allow_threads(|| inputs.iter().map(|(p, g)| score(p, g, &m)).collect());
    let s = MetricSummary::from_results(&results, m.top_k);
    let d = PyDict::new(py);
    d.set_item("images", s.images)?;
    d.set_item("top1_accuracy", s.top1())?;
    d.set_item("topk_accuracy", (1..=m.top_k.max(1)).map(|k| s.topk(k)).collect::<Vec<_>>())?;
    d.set_item("no_grasp", s.no_grasp_share())?;
    let per: PyResult<Vec<_>> = results.iter().map(|r| image_dict(py, r)).collect();
    d.set_item("per_image", per?)?;
    Ok(d)
}

/// A map `(H, W)` → (width, height, values row-major).
fn map_of(a: &PyReadonlyArray2<f32>) -> (usize, usize, Vec<f32>) {
    let s = a.shape();
    (s[1], s[0], a.as_array().iter().copied().collect())
}

/// Quality, cos 2θ, sin 2θ and width / 150 maps `(H, W)` → the best grasps `(K, 6)`:
/// the maps smoothed (Gaussian σ 2, 2, 1), then the quality's local maxima at least
/// `min_distance` apart and above `threshold`, best first.
#[pyfunction]
#[pyo3(signature = (quality, cos, sin, width, max_grasps = 5, threshold = 0.2, min_distance = 20))]
#[allow(clippy::too_many_arguments)]
fn detect_grasps<'py>(
    py: Python<'py>,
    quality: PyReadonlyArray2<f32>,
    cos: PyReadonlyArray2<f32>,
    sin: PyReadonlyArray2<f32>,
    width: PyReadonlyArray2<f32>,
    max_grasps: usize,
    threshold: f32,
    min_distance: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (w, h, q) = map_of(&quality);
    let mut maps = Vec::new();
    for (name, a) in [("cos", &cos), ("sin", &sin), ("width", &width)] {
        let (mw, mh, v) = map_of(a);
        if (mw, mh) != (w, h) {
            return Err(value_error(format!("{name}: shape ({mh}, {mw}), quality is ({h}, {w})")));
        }
        maps.push(v);
    }
    let width_map = maps.pop().expect("three maps");
    let sin_map = maps.pop().expect("three maps");
    let cos_map = maps.pop().expect("three maps");
    let m = GraspMaps::new(w, h, q, cos_map, sin_map, width_map).map_err(|e| value_error(e.to_string()))?;
    let cfg = PostprocessConfig { threshold, min_distance, ..PostprocessConfig::default() };
    let gs = py.allow_threads(|| detect(&m, &cfg, max_grasps));
    Ok(grasps_array(py, &gs))
}

/// The training targets of rectangles `(M, 4, 2)` (view pixels) on a `size²` grid:
/// `(4, size, size)` float32 — quality (1 in each rectangle's middle third), cos 2θ,
/// sin 2θ, opening / 150.
#[pyfunction]
#[pyo3(signature = (rects, size = 224))]
fn make_targets<'py>(
    py: Python<'py>,
    rects: PyReadonlyArray3<f64>,
    size: usize,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    if !(1..=4096).contains(&size) {
        return Err(value_error(format!("size {size} is not in 1..=4096")));
    }
    let rs = rects_of("rects", &rects)?;
    let t = py.allow_threads(|| gtpcl_data::targets::make_targets(&rs, size));
    let mut v = Vec::with_capacity(4 * size * size);
    for m in [&t.quality, &t.cos, &t.sin, &t.width] {
        v.extend_from_slice(m);
    }
    Ok(Array3::from_shape_vec((4, size, size), v).expect("4 maps").into_pyarray(py))
}

/// RGB `(H, W, 3)` uint8 → PNG bytes.
#[pyfunction]
fn encode_rgb_png<'py>(py: Python<'py>, rgb: numpy::PyReadonlyArray3<u8>) -> PyResult<Bound<'py, PyBytes>> {
    let s = rgb.shape();
    if s[2] != 3 || s[0] == 0 || s[1] == 0 {
        return Err(value_error(format!("rgb: shape {s:?}, expected (H, W, 3) uint8")));
    }
    let img = RgbImage { width: s[1], height: s[0], data: rgb.as_array().iter().copied().collect() };
    let b = gtpcl_data::io::encode_rgb_png(&img).map_err(|e| value_error(e.to_string()))?;
    Ok(PyBytes::new(py, &b))
}

/// Depth `(H, W)` float32 metres (NaN or ≤ 0: no reading) → a 16-bit PNG in units of
/// `scale` metres (0.001: millimetres), as the service reads it.
#[pyfunction]
#[pyo3(signature = (depth, scale = 0.001))]
fn encode_depth_png<'py>(
    py: Python<'py>,
    depth: PyReadonlyArray2<f32>,
    scale: f32,
) -> PyResult<Bound<'py, PyBytes>> {
    let s = depth.shape();
    if s[0] == 0 || s[1] == 0 {
        return Err(value_error(format!("depth: shape {s:?}, expected (H, W) float32")));
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(value_error(format!("scale {scale} must be positive")));
    }
    let img = DepthImage { width: s[1], height: s[0], data: depth.as_array().iter().copied().collect() };
    let b = gtpcl_data::io::encode_depth_png(&img, scale).map_err(|e| value_error(e.to_string()))?;
    Ok(PyBytes::new(py, &b))
}

/// A grasp dataset folder (Cornell, Jacquard, ivalab crops, REGRAD, CBRGD; the layout
/// is detected), its samples sorted by id.
#[pyclass(module = "gtpcl")]
struct Dataset {
    inner: gtpcl_data::Dataset,
}

#[pymethods]
impl Dataset {
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        let inner = gtpcl_data::Dataset::open(&path, ScanOptions::default())
            .map_err(|e| value_error(e.to_string()))?;
        Ok(Dataset { inner })
    }

    fn __len__(&self) -> usize {
        self.inner.samples.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset({:?}, format={}, {} samples)",
            self.inner.root,
            self.inner.format.name(),
            self.inner.samples.len()
        )
    }

    /// The layout: `cornell`, `jacquard`, `ivalab`, `regrad` or `cbrgd`.
    #[getter]
    fn format(&self) -> &'static str {
        self.inner.format.name()
    }

    /// Image ids, sorted.
    #[getter]
    fn ids(&self) -> Vec<String> {
        self.inner.samples.iter().map(|s| s.id.clone()).collect()
    }

    /// Object ids (None where the layout has none), in the order of `ids`.
    #[getter]
    fn object_ids(&self) -> Vec<Option<String>> {
        self.inner.samples.iter().map(|s| s.object_id.clone()).collect()
    }

    /// Sample `key` (an index or an id): a dict with `id`, `object_id`, `rgb` `(H, W, 3)`
    /// uint8 or None, `depth` `(H, W)` float32 metres with NaN holes or None, and
    /// `rects` `(M, 4, 2)` in source pixels.
    fn load<'py>(&self, py: Python<'py>, key: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.inner.samples.len();
        let i = if let Ok(k) = key.extract::<i64>() {
            let k = if k < 0 { k + n as i64 } else { k };
            if !(0..n as i64).contains(&k) {
                return Err(PyIndexError::new_err(format!("index {k} out of range for {n} samples")));
            }
            k as usize
        } else {
            let id: String = key.extract()?;
            self.inner.index_of(&id).ok_or_else(|| value_error(format!("no sample `{id}`")))?
        };
        let r = &self.inner.samples[i];
        let opts = LoadOptions {
            rgb: r.rgb.is_some(),
            depth: r.depth.is_some(),
            mask: false,
            labels: Labels::Optional,
        };
        let s = py.allow_threads(|| self.inner.load(i, &opts)).map_err(|e| value_error(e.to_string()))?;
        let d = PyDict::new(py);
        d.set_item("id", &s.id)?;
        d.set_item("object_id", &s.object_id)?;
        match &s.rgb {
            Some(img) => d.set_item(
                "rgb",
                Array3::from_shape_vec((img.height, img.width, 3), img.data.clone())
                    .expect("H × W × 3")
                    .into_pyarray(py),
            )?,
            None => d.set_item("rgb", py.None())?,
        }
        match &s.depth {
            Some(img) => d.set_item(
                "depth",
                Array2::from_shape_vec((img.height, img.width), img.data.clone())
                    .expect("H × W")
                    .into_pyarray(py),
            )?,
            None => d.set_item("depth", py.None())?,
        }
        d.set_item("rects", rects_array(py, &s.rects))?;
        Ok(d)
    }
}

#[pymodule]
fn _gtpcl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(iou, m)?)?;
    m.add_function(wrap_pyfunction!(iou_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(iou_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_to_rect, m)?)?;
    m.add_function(wrap_pyfunction!(rect_to_grasp, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_image, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(detect_grasps, m)?)?;
    m.add_function(wrap_pyfunction!(make_targets, m)?)?;
    m.add_function(wrap_pyfunction!(encode_rgb_png, m)?)?;
    m.add_function(wrap_pyfunction!(encode_depth_png, m)?)?;
    m.add_class::<Dataset>()?;
    Ok(())
}
