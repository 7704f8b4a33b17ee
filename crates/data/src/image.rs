//! Plain row-major image buffers: 8-bit RGB, 8-bit grey and float depth in metres.
//!
//! Depth holes (sensor dropouts, Cornell pixels without a point, Jacquard stereo's −1)
//! are NaN from the moment a file is read; [`crate::inpaint`] fills them.

/// Grey levels of a depth map, near = bright, scaled to its own range.
pub fn depth_to_gray(d: &[f32]) -> Vec<u8> {
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for &v in d.iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    let span = (hi - lo).max(1e-6);
    d.iter().map(|&v| if v.is_finite() { (255.0 * (hi - v) / span) as u8 } else { 0 }).collect()
}

/// 8-bit RGB, interleaved, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width × height × 3` bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// A black image.
    pub fn new(width: usize, height: usize) -> Self {
        RgbImage { width, height, data: vec![0; width * height * 3] }
    }

    /// Wraps raw bytes (`data.len()` must be `width × height × 3`).
    pub fn from_raw(width: usize, height: usize, data: Vec<u8>) -> Self {
        assert_eq!(data.len(), width * height * 3, "RGB buffer size");
        RgbImage { width, height, data }
    }

    /// The pixel at `(x, y)`.
    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Sets the pixel at `(x, y)` if it is inside the image.
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Copies `src` with its top-left corner at `(x0, y0)` (clipped).
    pub fn blit(&mut self, src: &RgbImage, x0: usize, y0: usize) {
        for y in 0..src.height.min(self.height.saturating_sub(y0)) {
            let n = src.width.min(self.width.saturating_sub(x0)) * 3;
            let d = 3 * ((y0 + y) * self.width + x0);
            self.data[d..d + n].copy_from_slice(&src.data[3 * y * src.width..3 * y * src.width + n]);
        }
    }
}

/// 8-bit grey, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width × height` bytes.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// Wraps raw bytes (`data.len()` must be `width × height`).
    pub fn from_raw(width: usize, height: usize, data: Vec<u8>) -> Self {
        assert_eq!(data.len(), width * height, "grey buffer size");
        GrayImage { width, height, data }
    }
}

/// Depth in metres, row-major; NaN marks a hole.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width × height` values.
    pub data: Vec<f32>,
}

impl DepthImage {
    /// Wraps raw values (`data.len()` must be `width × height`).
    pub fn from_raw(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), width * height, "depth buffer size");
        DepthImage { width, height, data }
    }

    /// Number of NaN holes.
    pub fn holes(&self) -> usize {
        self.data.iter().filter(|v| v.is_nan()).count()
    }

    /// Smallest and largest valid depth, if any pixel is valid.
    pub fn range(&self) -> Option<(f32, f32)> {
        let mut it = self.data.iter().copied().filter(|v| !v.is_nan());
        let first = it.next()?;
        Some(it.fold((first, first), |(lo, hi), v| (lo.min(v), hi.max(v))))
    }
}
