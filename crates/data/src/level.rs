//! Levelling the table out of a depth view: the camera of a real rig is seldom square to the
//! table, so the table's depth is a ramp across the image. Jacquard's camera, for one, sees
//! its table 14 cm nearer at the bottom of the image than at the top (1.39e-4 m a source
//! pixel), more than the height of most objects on it and 2.8× the steepest tilt of the
//! synthetic scenes. After the normalisation's mean subtraction the near edge then looks
//! like an object, and a network trained on level tables puts its grasps there.
//!
//! [`level_table`] fits a plane to the view's depth by least squares, three times, each time
//! on the pixels within [`TABLE_BAND_M`] of the last plane (the table, not the objects on
//! it), and subtracts it, adding back the plane's depth at the view's centre: a level table
//! at the same distance, each object's height above it kept. A level table is left as it
//! is but for a constant, which the normalisation removes anyway.

/// How far from the fitted plane a pixel may be and still count as the table, metres.
pub const TABLE_BAND_M: f64 = 0.01;

/// Rounds of the fit, each on the last round's table pixels.
const ROUNDS: usize = 3;

/// Refuses levelling (`on`) for a `modality` without depth (field `level-depth`): the one
/// check, for inference flags and training settings alike.
pub fn check_input(on: bool, modality: crate::Modality) -> crate::error::Result<()> {
    if on && !modality.uses_depth() {
        return Err(crate::error::DataError::invalid(
            "level-depth",
            format!("the input is {}, which has no depth; levelling works on depth only", modality.name()),
        ));
    }
    Ok(())
}

/// Levels the table plane out of a `size × size` depth view (metres, no holes: the view is
/// inpainted first). Returns the plane that was removed, `[a, b, c]` for depth
/// `a·x + b·y + c` at pixel `(x, y)`, or `None` (the view unchanged) when there are too
/// few table pixels to fit one.
pub fn level_table(depth: &mut [f32], size: usize) -> Option<[f64; 3]> {
    debug_assert_eq!(depth.len(), size * size);
    let mut plane: Option<[f64; 3]> = None;
    for _ in 0..ROUNDS {
        let next = fit(depth, size, plane)?;
        plane = Some(next);
    }
    let [a, b, c] = plane?;
    let centre = (size as f64 - 1.0) / 2.0;
    let at_centre = a * centre + b * centre + c;
    for y in 0..size {
        for x in 0..size {
            let v = &mut depth[y * size + x];
            *v = (*v as f64 - (a * x as f64 + b * y as f64 + c) + at_centre) as f32;
        }
    }
    Some([a, b, c])
}

/// One least-squares fit of `a·x + b·y + c` to the pixels within the band of `last` (every
/// finite pixel without one); `None` when the normal equations are singular.
fn fit(depth: &[f32], size: usize, last: Option<[f64; 3]>) -> Option<[f64; 3]> {
    // Sums for the normal equations, coordinates centred for conditioning.
    let o = (size as f64 - 1.0) / 2.0;
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sz, mut sxz, mut syz) = (0.0, 0.0, 0.0);
    for y in 0..size {
        for x in 0..size {
            let z = depth[y * size + x] as f64;
            if !z.is_finite() {
                continue;
            }
            if let Some([a, b, c]) = last {
                if (z - (a * x as f64 + b * y as f64 + c)).abs() > TABLE_BAND_M {
                    continue;
                }
            }
            let (u, v) = (x as f64 - o, y as f64 - o);
            n += 1.0;
            (sx, sy, sxx, syy, sxy) = (sx + u, sy + v, sxx + u * u, syy + v * v, sxy + u * v);
            (sz, sxz, syz) = (sz + z, sxz + u * z, syz + v * z);
        }
    }
    if n < 3.0 {
        return None;
    }
    // Solve [[sxx sxy sx] [sxy syy sy] [sx sy n]] · [a b c'] = [sxz syz sz] by Cramer's rule.
    let m = [[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]];
    let r = [sxz, syz, sz];
    let det = det3(m);
    if det.abs() < 1e-12 * (sxx * syy * n).abs().max(1e-300) {
        return None;
    }
    let col = |k: usize| {
        let mut mk = m;
        for (row, rv) in mk.iter_mut().zip(r) {
            row[k] = rv;
        }
        det3(mk) / det
    };
    let (a, b, c0) = (col(0), col(1), col(2));
    // Back from centred coordinates: z = a(x − o) + b(y − o) + c0.
    Some([a, b, c0 - a * o - b * o])
}

fn det3(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table at 1.5 m at the centre, 1e-3 m nearer per row downwards and 2e-4 m farther per
    /// column, with a 6 cm box on it.
    fn tilted(size: usize) -> Vec<f32> {
        let c = (size as f64 - 1.0) / 2.0;
        let mut d = vec![0.0f32; size * size];
        for y in 0..size {
            for x in 0..size {
                let table = 1.5 - 1e-3 * (y as f64 - c) + 2e-4 * (x as f64 - c);
                let on_box = (10..20).contains(&x) && (12..24).contains(&y);
                d[y * size + x] = (table - if on_box { 0.06 } else { 0.0 }) as f32;
            }
        }
        d
    }

    #[test]
    fn a_tilted_table_comes_out_level_at_its_centre_depth_with_the_box_on_it() {
        let size = 32;
        let mut d = tilted(size);
        let [a, b, _] = level_table(&mut d, size).unwrap();
        assert!((a - 2e-4).abs() < 1e-9 && (b + 1e-3).abs() < 1e-9, "{a} {b}");
        let c = (size as f64 - 1.0) / 2.0;
        for y in 0..size {
            for x in 0..size {
                let on_box = (10..20).contains(&x) && (12..24).contains(&y);
                let want = 1.5 - if on_box { 0.06 } else { 0.0 };
                let got = d[y * size + x] as f64;
                assert!((got - want).abs() < 1e-5, "({x}, {y}): {got} against {want} (centre {c})");
            }
        }
    }

    #[test]
    fn a_level_table_is_left_as_it_is() {
        let size = 16;
        let mut d: Vec<f32> = (0..size * size).map(|i| if i % 7 == 0 { 1.2 } else { 1.25 }).collect();
        let before = d.clone();
        level_table(&mut d, size).unwrap();
        // The fit's first round sees the 5 cm "objects"; the later ones only the table.
        for (a, b) in d.iter().zip(&before) {
            assert!((a - b).abs() < 1e-4, "{a} {b}");
        }
    }

    #[test]
    fn too_few_pixels_leave_the_view_unchanged() {
        let mut d = vec![f32::NAN; 4];
        d[0] = 1.0;
        assert_eq!(level_table(&mut d, 2), None);
        assert_eq!(d[0], 1.0);
        assert!(d[1..].iter().all(|v| v.is_nan()));
    }
}
