//! Test-time augmentation: the network's maps averaged over flips and quarter turns of
//! its input, each turned back first.
//!
//! A view turned by `k` quarter turns (counter-clockwise on screen, `Tensor::rot90` over
//! (H, W)) and optionally flipped left–right shows every grasp at
//! `θ' = ±θ + k·π/2` (− where flipped): the quality and width maps only move, while the
//! angle's `(cos 2θ, sin 2θ)` also turns — `cos 2θ = (−1)^k cos 2θ'` and
//! `sin 2θ = ∓(−1)^k sin 2θ'`. Averaging `(cos 2θ, sin 2θ)` is averaging the angle as a
//! vector on the doubled circle, so opposite guesses cancel instead of meeting halfway.
//!
//! This is the batched, on-device form that `eval` runs; `gtpcl_infer::tta` is the same
//! on plain arrays for any engine (what `predict` and the service run), and a test here
//! holds the two equal.

pub use gtpcl_infer::tta::Tta;
use gtpcl_nets::GraspOutput;
use tch::Tensor;

/// `x` (`(B, C, S, S)`) mirrored left–right if `flip`, then turned `k` quarter turns.
pub fn transform(x: &Tensor, flip: bool, k: i64) -> Tensor {
    let x = if flip { x.flip([3]) } else { x.shallow_clone() };
    if k % 4 == 0 {
        x
    } else {
        x.rot90(k, [2, 3])
    }
}

/// Maps predicted on `transform(x, flip, k)` brought back to `x`'s frame.
pub fn untransform(out: &GraspOutput, flip: bool, k: i64) -> GraspOutput {
    let back = |t: &Tensor| {
        let t = if k % 4 == 0 { t.shallow_clone() } else { t.rot90(-k, [2, 3]) };
        if flip {
            t.flip([3])
        } else {
            t
        }
    };
    let turn = if k % 2 == 1 { -1.0 } else { 1.0 };
    let mirror = if flip { -1.0 } else { 1.0 };
    GraspOutput {
        quality: back(&out.quality),
        cos: back(&out.cos) * turn,
        sin: back(&out.sin) * (turn * mirror),
        width: back(&out.width),
    }
}

/// The mean of `forward`'s maps over the transforms of `tta` (`forward` itself for
/// [`Tta::Off`]). Shapes as `forward`'s: `(B, C, S, S)` in, four `(B, 1, S, S)` maps out.
pub fn forward_tta(forward: &dyn Fn(&Tensor) -> GraspOutput, x: &Tensor, tta: Tta) -> GraspOutput {
    if tta == Tta::Off {
        return forward(x);
    }
    let ts = tta.transforms();
    let n = ts.len() as f64;
    let mut sum: Option<GraspOutput> = None;
    for (flip, k) in ts {
        let o = untransform(&forward(&transform(x, flip, k)), flip, k);
        sum = Some(match sum {
            None => o,
            Some(s) => GraspOutput {
                quality: s.quality + o.quality,
                cos: s.cos + o.cos,
                sin: s.sin + o.sin,
                width: s.width + o.width,
            },
        });
    }
    let s = sum.expect("at least one pass");
    GraspOutput { quality: s.quality / n, cos: s.cos / n, sin: s.sin / n, width: s.width / n }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_data::targets::{make_targets, Targets};
    use gtpcl_grasp::{Grasp, GraspRect};

    const S: usize = 32;

    fn maps(t: &Targets) -> GraspOutput {
        let m = |v: &[f32]| Tensor::from_slice(v).view([1, 1, S as i64, S as i64]);
        GraspOutput { quality: m(&t.quality), cos: m(&t.cos), sin: m(&t.sin), width: m(&t.width) }
    }

    /// A point of the view moved as `transform` moves the pixels: the mirror sends
    /// column x to S−1−x; one quarter turn sends (x, y) to (y, S−1−x).
    fn moved(p: [f64; 2], flip: bool, k: i64) -> [f64; 2] {
        let last = S as f64 - 1.0;
        let mut p = if flip { [last - p[0], p[1]] } else { p };
        for _ in 0..k {
            p = [p[1], last - p[0]];
        }
        p
    }

    fn close(a: &Tensor, b: &Tensor) -> bool {
        (a - b).abs().max().double_value(&[]) < 1e-6
    }

    #[test]
    fn the_target_maps_of_a_turned_view_turn_back_to_the_views_own() {
        // Two grasps at angles that no quarter turn or mirror maps onto themselves.
        let rects: Vec<GraspRect> =
            [Grasp::new(12.3, 14.6, 0.4, 13.0, 5.0), Grasp::new(21.4, 19.2, -1.1, 9.0, 4.0)]
                .iter()
                .map(|g| g.to_rect())
                .collect();
        let own = maps(&make_targets(&rects, S));
        for (flip, k) in Tta::D4.transforms() {
            let seen: Vec<GraspRect> =
                rects.iter().map(|r| GraspRect { corners: r.corners.map(|c| moved(c, flip, k)) }).collect();
            let theirs = make_targets(&seen, S);
            // The pixels move as transform moves the input's...
            let shown = transform(&own.quality, flip, k);
            assert!(close(&shown, &maps(&theirs).quality), "flip {flip} k {k}: quality moved");
            // ... and the maps predicted there come back as the view's own, angle included.
            // (The angle maps are compared where there is a grasp: elsewhere the targets
            // hold angle 0, which no turn keeps.)
            let back = untransform(&maps(&theirs), flip, k);
            let on = &own.quality;
            let (bc, bs, oc, os) = (&back.cos * on, &back.sin * on, &own.cos * on, &own.sin * on);
            for (a, b, what) in [
                (&back.quality, &own.quality, "quality"),
                (&bc, &oc, "cos"),
                (&bs, &os, "sin"),
                (&back.width, &own.width, "width"),
            ] {
                assert!(close(a, b), "flip {flip} k {k}: {what} not turned back");
            }
        }
    }

    #[test]
    fn averaging_passes_of_an_equivariant_forward_changes_nothing() {
        let rects = [Grasp::new(15.2, 10.7, 0.9, 12.0, 5.0).to_rect()];
        let t = make_targets(&rects, S);
        // A "network" that returns the target maps of what it is shown: exactly equivariant.
        let x = Tensor::from_slice(&t.quality).view([1, 1, S as i64, S as i64]);
        let truth = maps(&t);
        let oracle = |input: &Tensor| -> GraspOutput {
            // Identify the pass by where the quality mass went, then build its maps.
            for (flip, k) in Tta::D4.transforms() {
                if close(input, &transform(&x, flip, k)) {
                    let seen: Vec<GraspRect> = rects
                        .iter()
                        .map(|r| GraspRect { corners: r.corners.map(|c| moved(c, flip, k)) })
                        .collect();
                    return maps(&make_targets(&seen, S));
                }
            }
            panic!("an input that is no transform of x");
        };
        for tta in [Tta::Off, Tta::Flip, Tta::Turns, Tta::D4] {
            let o = forward_tta(&oracle, &x, tta);
            let on = &truth.quality;
            let (oc, os, tc, ts) = (&o.cos * on, &o.sin * on, &truth.cos * on, &truth.sin * on);
            assert!(close(&oc, &tc) && close(&os, &ts) && close(&o.quality, on), "{tta:?}");
        }
        assert_eq!([Tta::Off, Tta::Flip, Tta::Turns, Tta::D4].map(Tta::passes), [1, 2, 4, 8]);
    }

    #[test]
    fn the_tensor_form_equals_the_engine_free_form() {
        // A forward that is not equivariant (it weighs pixels by position), so that every
        // transform and its undoing must agree between the two forms pixel for pixel.
        let s = 8usize;
        let x: Vec<f32> = (0..2 * s * s).map(|i| ((i * 37) % 23) as f32 / 23.0 - 0.4).collect();
        let net = |v: &[f32]| -> gtpcl_grasp::postprocess::GraspMaps {
            let n = s * s;
            let f =
                |c: usize, k: f32| (0..n).map(|i| v[c * n + i] * (1.0 + k * i as f32 / n as f32)).collect();
            gtpcl_grasp::postprocess::GraspMaps::new(s, s, f(0, 0.5), f(1, -0.3), f(0, 0.9), f(1, 0.2))
                .unwrap()
        };
        let tensor_net = |t: &Tensor| -> GraspOutput {
            let v = Vec::<f32>::try_from(&t.contiguous().view([-1])).unwrap();
            let m = net(&v);
            let map = |v: &[f32]| Tensor::from_slice(v).view([1, 1, s as i64, s as i64]);
            GraspOutput {
                quality: map(&m.quality),
                cos: map(&m.cos),
                sin: map(&m.sin),
                width: map(&m.opening),
            }
        };
        let xt = Tensor::from_slice(&x).view([1, 2, s as i64, s as i64]);
        for tta in [Tta::Flip, Tta::Turns, Tta::D4] {
            let a = forward_tta(&tensor_net, &xt, tta);
            let b = gtpcl_infer::tta::forward_tta::<()>(&x, s, tta, |v| Ok(net(v))).unwrap();
            for (t, v, what) in [
                (&a.quality, &b.quality, "quality"),
                (&a.cos, &b.cos, "cos"),
                (&a.sin, &b.sin, "sin"),
                (&a.width, &b.opening, "width"),
            ] {
                let t = Vec::<f32>::try_from(&t.contiguous().view([-1])).unwrap();
                let d = t.iter().zip(v).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
                assert!(d < 1e-6, "{tta:?} {what}: {d}");
            }
        }
    }
}
