//! Test-time augmentation on plain arrays: the network's maps averaged over flips and
//! quarter turns of its input, each turned back first — for any [`crate::Engine`].
//!
//! A view turned by `k` quarter turns (counter-clockwise on screen: the array turned from
//! its rows towards its columns, as `torch.rot90(x, k, dims=(2, 3))` turns it) and
//! optionally mirrored left–right first shows every grasp at `θ' = ±θ + k·π/2` (− where
//! mirrored): the quality and width maps only move, while the angle's `(cos 2θ, sin 2θ)`
//! also turns — `cos 2θ = (−1)^k cos 2θ'` and `sin 2θ = ∓(−1)^k sin 2θ'`. Averaging
//! `(cos 2θ, sin 2θ)` averages the angle as a vector on the doubled circle, so opposite
//! guesses cancel instead of meeting halfway. `gtpcl_learn::tta` does the same on
//! batched tensors for evaluation on a device; a test there holds the two equal.

use gtpcl_grasp::postprocess::GraspMaps;
use serde::{Deserialize, Serialize};

/// Which transforms of the input are averaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Tta {
    /// The image as it is (one pass).
    #[default]
    Off,
    /// The image and its left–right mirror (two passes).
    Flip,
    /// The four quarter turns (four passes).
    Turns,
    /// The four turns of the image and of its mirror (eight passes).
    D4,
}

impl Tta {
    /// The (mirrored, quarter turns) of each pass.
    pub fn transforms(self) -> Vec<(bool, i64)> {
        match self {
            Tta::Off => vec![(false, 0)],
            Tta::Flip => vec![(false, 0), (true, 0)],
            Tta::Turns => (0..4).map(|k| (false, k)).collect(),
            Tta::D4 => (0..8).map(|i| (i >= 4, i % 4)).collect(),
        }
    }

    /// Its name as flags and files spell it (`off`, `flip`, `turns`, `d4`).
    pub fn name(self) -> &'static str {
        match self {
            Tta::Off => "off",
            Tta::Flip => "flip",
            Tta::Turns => "turns",
            Tta::D4 => "d4",
        }
    }

    /// No augmentation.
    pub fn is_off(&self) -> bool {
        *self == Tta::Off
    }

    /// Forward passes per image.
    pub fn passes(self) -> usize {
        self.transforms().len()
    }
}

/// Moves every `s × s` plane of `x` (planes laid one after another): mirrored left–right
/// if `flip`, then turned `k` quarter turns.
pub fn transform_planes(x: &[f32], s: usize, flip: bool, k: i64) -> Vec<f32> {
    let k = k.rem_euclid(4);
    let last = s - 1;
    let mut out = vec![0.0; x.len()];
    for (src, dst) in x.chunks_exact(s * s).zip(out.chunks_exact_mut(s * s)) {
        for y in 0..s {
            for xo in 0..s {
                // The output pixel (xo, y) shows the input pixel that the turns bring there:
                // one turn takes (x, y) to (y, S−1−x), so undo them from the output.
                let (mut px, mut py) = (xo, y);
                for _ in 0..k {
                    (px, py) = (last - py, px);
                }
                if flip {
                    px = last - px;
                }
                dst[y * s + xo] = src[py * s + px];
            }
        }
    }
    out
}

/// The inverse of [`transform_planes`].
pub fn untransform_planes(x: &[f32], s: usize, flip: bool, k: i64) -> Vec<f32> {
    let turned_back = transform_planes(x, s, false, -k);
    if flip {
        transform_planes(&turned_back, s, true, 0)
    } else {
        turned_back
    }
}

/// Maps predicted on the input moved by `(flip, k)` brought back to the input's frame.
pub fn untransform_maps(m: &GraspMaps, flip: bool, k: i64) -> GraspMaps {
    let s = m.width;
    let back = |v: &[f32], sign: f32| -> Vec<f32> {
        untransform_planes(v, s, flip, k).into_iter().map(|x| x * sign).collect()
    };
    let turn = if k.rem_euclid(2) == 1 { -1.0 } else { 1.0 };
    let mirror = if flip { -1.0 } else { 1.0 };
    GraspMaps {
        width: m.width,
        height: m.height,
        quality: back(&m.quality, 1.0),
        cos: back(&m.cos, turn),
        sin: back(&m.sin, turn * mirror),
        opening: back(&m.opening, 1.0),
    }
}

/// The mean of `forward`'s maps over the transforms of `tta` for one `(C, S, S)` input
/// (`forward` itself for [`Tta::Off`]).
pub fn forward_tta<E>(
    x: &[f32],
    s: usize,
    tta: Tta,
    mut forward: impl FnMut(&[f32]) -> Result<GraspMaps, E>,
) -> Result<GraspMaps, E> {
    if tta == Tta::Off {
        return forward(x);
    }
    let ts = tta.transforms();
    let n = ts.len() as f32;
    let mut sum: Option<GraspMaps> = None;
    for (flip, k) in ts {
        let o = untransform_maps(&forward(&transform_planes(x, s, flip, k))?, flip, k);
        sum = Some(match sum {
            None => o,
            Some(mut acc) => {
                for (a, b) in [
                    (&mut acc.quality, &o.quality),
                    (&mut acc.cos, &o.cos),
                    (&mut acc.sin, &o.sin),
                    (&mut acc.opening, &o.opening),
                ] {
                    a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
                }
                acc
            }
        });
    }
    let mut m = sum.expect("at least one pass");
    for v in [&mut m.quality, &mut m.cos, &mut m.sin, &mut m.opening] {
        v.iter_mut().for_each(|a| *a /= n);
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_data::targets::make_targets;
    use gtpcl_grasp::{Grasp, GraspRect};

    const S: usize = 32;

    /// Where `transform_planes` sends a point: the mirror sends column x to S−1−x; one
    /// quarter turn sends (x, y) to (y, S−1−x).
    fn moved(p: [f64; 2], flip: bool, k: i64) -> [f64; 2] {
        let last = S as f64 - 1.0;
        let mut p = if flip { [last - p[0], p[1]] } else { p };
        for _ in 0..k {
            p = [p[1], last - p[0]];
        }
        p
    }

    fn maps(rects: &[GraspRect]) -> GraspMaps {
        let t = make_targets(rects, S);
        GraspMaps::new(S, S, t.quality, t.cos, t.sin, t.width).unwrap()
    }

    #[test]
    fn a_pixel_moves_as_a_point_does_and_comes_back() {
        let mut x = vec![0.0; 2 * S * S];
        x[5 * S + 3] = 1.0; // (3, 5) of the first plane
        x[S * S + 20 * S + 7] = 2.0; // (7, 20) of the second
        for (flip, k) in Tta::D4.transforms() {
            let t = transform_planes(&x, S, flip, k);
            let [a, b] = [moved([3.0, 5.0], flip, k), moved([7.0, 20.0], flip, k)];
            assert_eq!(t[a[1] as usize * S + a[0] as usize], 1.0, "flip {flip} k {k}");
            assert_eq!(t[S * S + b[1] as usize * S + b[0] as usize], 2.0, "flip {flip} k {k}");
            assert_eq!(untransform_planes(&t, S, flip, k), x, "flip {flip} k {k}");
        }
    }

    #[test]
    fn the_target_maps_of_a_moved_view_come_back_as_the_views_own() {
        // Two grasps at angles that no quarter turn or mirror maps onto themselves.
        let rects: Vec<GraspRect> =
            [Grasp::new(12.3, 14.6, 0.4, 13.0, 5.0), Grasp::new(21.4, 19.2, -1.1, 9.0, 4.0)]
                .iter()
                .map(|g| g.to_rect())
                .collect();
        let own = maps(&rects);
        for (flip, k) in Tta::D4.transforms() {
            let seen: Vec<GraspRect> =
                rects.iter().map(|r| GraspRect { corners: r.corners.map(|c| moved(c, flip, k)) }).collect();
            let theirs = maps(&seen);
            assert_eq!(transform_planes(&own.quality, S, flip, k), theirs.quality, "flip {flip} k {k}");
            let back = untransform_maps(&theirs, flip, k);
            for i in (0..S * S).filter(|&i| own.quality[i] > 0.0) {
                assert!((back.cos[i] - own.cos[i]).abs() < 1e-5, "cos at {i}, flip {flip} k {k}");
                assert!((back.sin[i] - own.sin[i]).abs() < 1e-5, "sin at {i}, flip {flip} k {k}");
                assert!((back.opening[i] - own.opening[i]).abs() < 1e-6);
            }
        }
        // A forward that answers each moved view with its true maps averages to the view's own.
        let (mut calls, t) = (0, Tta::D4);
        let avg = forward_tta::<()>(&own.quality, S, t, |x| {
            calls += 1;
            let pass = t.transforms()[calls - 1];
            assert_eq!(x, transform_planes(&own.quality, S, pass.0, pass.1));
            let seen: Vec<GraspRect> = rects
                .iter()
                .map(|r| GraspRect { corners: r.corners.map(|c| moved(c, pass.0, pass.1)) })
                .collect();
            Ok(maps(&seen))
        })
        .unwrap();
        assert_eq!(calls, 8);
        assert_eq!(avg.quality, own.quality);
        for i in (0..S * S).filter(|&i| own.quality[i] > 0.0) {
            assert!((avg.cos[i] - own.cos[i]).abs() < 1e-5 && (avg.sin[i] - own.sin[i]).abs() < 1e-5);
        }
    }
}
