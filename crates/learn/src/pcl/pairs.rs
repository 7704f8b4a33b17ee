//! PCL's training pairs: two augmented views of each image with their exact source → view
//! maps, and which feature cells of one view are positives of which cells of the other.

use super::{PclConfig, CELL};
use crate::error::Result;
use gtpcl_data::image::RgbImage;
use gtpcl_data::sparse::keyed_seed;
use gtpcl_data::transform::{make_view, Affine, Augmentation, View};
use gtpcl_data::{Dataset, Frame, Labels, LoadOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Source-pixel centres of a view's feature cells (row-major) and the cells' bin
/// diagonal in source pixels.
pub fn cell_centres(affine: &Affine, size: usize) -> (Vec<[f64; 2]>, f64) {
    let inv = affine.inverse();
    let g = size / CELL;
    let half = (CELL as f64 - 1.0) / 2.0;
    let mut c = Vec::with_capacity(g * g);
    for v in 0..g {
        for u in 0..g {
            c.push(inv.apply([(u * CELL) as f64 + half, (v * CELL) as f64 + half]));
        }
    }
    let diag = CELL as f64 * std::f64::consts::SQRT_2 / affine.scale();
    (c, diag)
}

/// The positive mask `P[i·N + j]` (cell i of view 1, cell j of view 2): `d_ij < η`.
pub fn positives(a1: &Affine, a2: &Affine, size: usize, eta: f64) -> Vec<u8> {
    let (c1, d1) = cell_centres(a1, size);
    let (c2, d2) = cell_centres(a2, size);
    let norm = d1.max(d2);
    let mut m = vec![0u8; c1.len() * c2.len()];
    for (i, p) in c1.iter().enumerate() {
        for (j, q) in c2.iter().enumerate() {
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() / norm;
            m[i * c2.len() + j] = (d < eta) as u8;
        }
    }
    m
}

/// Brightness, contrast and saturation jitter of a planar `3 × S × S` RGB in `[0, 1]`.
pub fn colour_jitter(rgb: &mut [f32], strength: f64, rng: &mut impl Rng) {
    if strength <= 0.0 {
        return;
    }
    let mut f = || rng.gen_range(1.0 - strength..=1.0 + strength) as f32;
    let (b, c, s) = (f(), f(), f());
    let n = rgb.len() / 3;
    let mean = rgb.iter().sum::<f32>() / rgb.len().max(1) as f32;
    for v in rgb.iter_mut() {
        *v = ((*v * b - mean) * c + mean).clamp(0.0, 1.0);
    }
    for i in 0..n {
        let grey = (rgb[i] + rgb[n + i] + rgb[2 * n + i]) / 3.0;
        for k in 0..3 {
            let v = &mut rgb[k * n + i];
            *v = (grey + s * (*v - grey)).clamp(0.0, 1.0);
        }
    }
}

/// Two views of each image of a batch, and their positive masks.
#[derive(Debug)]
pub struct PairBatch {
    /// View 1 inputs, `B × C × S × S`.
    pub v1: Vec<f32>,
    /// View 2 inputs.
    pub v2: Vec<f32>,
    /// Positive masks, `B × N × N` (view 1 cell, view 2 cell).
    pub mask: Vec<u8>,
    /// Batch size.
    pub len: usize,
}

pub(super) fn make_view_pair(
    ds: &Dataset,
    index: usize,
    cfg: &PclConfig,
    epoch: u64,
) -> Result<(View, View)> {
    let opts = LoadOptions::for_modality(cfg.modality, Labels::Ignore);
    let sample = ds.load(index, &opts)?;
    let mut out = Vec::with_capacity(2);
    for k in 0..2 {
        let key = format!("{}#pcl{epoch}#{k}", sample.id);
        let mut rng = ChaCha8Rng::seed_from_u64(keyed_seed(cfg.seed, &key));
        let aug = Augmentation::random(&cfg.augment, &mut rng);
        let frame = Frame::protocol(ds.format.framing()).levelled_as(cfg.level_depth);
        let mut view = make_view(&sample, frame, &aug, cfg.size)?;
        if let Some(rgb) = view.rgb.as_mut() {
            colour_jitter(rgb, cfg.colour_jitter, &mut rng);
        }
        out.push(view);
    }
    let v2 = out.pop().expect("two views");
    Ok((out.pop().expect("two views"), v2))
}

pub(super) fn make_pair_batch(
    ds: &Dataset,
    items: &[usize],
    cfg: &PclConfig,
    epoch: u64,
) -> Result<PairBatch> {
    let mut b = PairBatch { v1: Vec::new(), v2: Vec::new(), mask: Vec::new(), len: items.len() };
    for &i in items {
        let (a, c) = make_view_pair(ds, i, cfg, epoch)?;
        b.v1.extend(a.input(cfg.modality)?);
        b.v2.extend(c.input(cfg.modality)?);
        b.mask.extend(positives(&a.affine, &c.affine, cfg.size, cfg.eta));
    }
    Ok(b)
}

/// A picture for people of the positive pairs of two views (debugging the geometry):
/// view 1 and view 2 side by side with the cells of view 2 that match a few cells of
/// view 1 outlined in the same colour.
pub fn pair_picture(v1: &View, v2: &View, eta: f64) -> RgbImage {
    let m = positives(&v1.affine, &v2.affine, v1.size, eta);
    let g = v1.size / CELL;
    let n = g * g;
    let (mut a, mut b) = (v1.display_rgb(), v2.display_rgb());
    for (k, i) in [n / 2 + g / 2, g + 1, n - g - 2].into_iter().enumerate() {
        let c = gtpcl_picture::plot::PALETTE[k];
        let box_at = |img: &mut RgbImage, cell: usize| {
            let (x0, y0) = ((cell % g * CELL) as f64, (cell / g * CELL) as f64);
            let e = CELL as f64 - 1.0;
            let r =
                gtpcl_grasp::GraspRect { corners: [[x0, y0], [x0 + e, y0], [x0 + e, y0 + e], [x0, y0 + e]] };
            gtpcl_picture::draw::draw_rect(img, &r, c, c);
        };
        box_at(&mut a, i);
        for j in 0..n {
            if m[i * n + j] == 1 {
                box_at(&mut b, j);
            }
        }
    }
    gtpcl_picture::draw::hstack(&[a, b], 4)
}
