//! Filling depth holes (NaN) before normalisation (SPEC §3).
//!
//! A push–pull diffusion fill: valid pixels are averaged down an image pyramid until
//! every level-cell has support, then the coarse averages are pulled back up into the
//! holes, and a few Jacobi smoothing sweeps over the hole pixels alone blend the seam.
//! Valid pixels are never changed. This is the diffusion-style fill the field uses
//! (OpenCV's Navier–Stokes / Telea inpainting plays the same role in the reference
//! code) at O(pixels) cost, so it stays cheap at 1024².

use crate::image::DepthImage;

/// Fills every NaN of `img`; an image without a single valid pixel becomes all zeros
/// (returned as `false`, so callers can report it rather than train on it).
pub fn inpaint(img: &mut DepthImage) -> bool {
    let (w, h) = (img.width, img.height);
    if img.data.iter().all(|v| !v.is_nan()) {
        return true;
    }
    if img.data.iter().all(|v| v.is_nan()) {
        img.data.fill(0.0);
        return false;
    }
    let filled = push_pull(&img.data, w, h);
    let holes: Vec<usize> = (0..w * h).filter(|&i| img.data[i].is_nan()).collect();
    let mut cur = filled;
    // A few Jacobi sweeps over hole pixels (4-neighbour mean), valid pixels fixed.
    for _ in 0..8 {
        let prev = cur.clone();
        for &i in &holes {
            let (x, y) = (i % w, i / w);
            let mut s = 0.0;
            let mut n = 0.0;
            if x > 0 {
                s += prev[i - 1];
                n += 1.0;
            }
            if x + 1 < w {
                s += prev[i + 1];
                n += 1.0;
            }
            if y > 0 {
                s += prev[i - w];
                n += 1.0;
            }
            if y + 1 < h {
                s += prev[i + w];
                n += 1.0;
            }
            cur[i] = s / n;
        }
    }
    img.data = cur;
    true
}

/// Pyramid fill: returns a copy of `data` (NaN = hole) with every hole set from the
/// nearest pyramid level that has support there.
fn push_pull(data: &[f32], w: usize, h: usize) -> Vec<f32> {
    // Push: weighted averages down to 1×1.
    let mut levels: Vec<(Vec<f32>, Vec<f32>, usize, usize)> = Vec::new();
    let (v0, w0): (Vec<f32>, Vec<f32>) =
        data.iter().map(|&v| if v.is_nan() { (0.0, 0.0) } else { (v, 1.0) }).unzip();
    levels.push((v0, w0, w, h));
    while {
        let (_, _, lw, lh) = levels.last().unwrap();
        *lw > 1 || *lh > 1
    } {
        let (sum, wt, lw, lh) = levels.last().unwrap();
        let (nw, nh) = (lw.div_ceil(2), lh.div_ceil(2));
        let mut ns = vec![0.0f32; nw * nh];
        let mut nwt = vec![0.0f32; nw * nh];
        for y in 0..*lh {
            for x in 0..*lw {
                let (i, j) = (y * lw + x, (y / 2) * nw + x / 2);
                ns[j] += sum[i];
                nwt[j] += wt[i];
            }
        }
        levels.push((ns, nwt, nw, nh));
    }
    // Pull: from the coarsest level, fill cells without support from the parent.
    let mut parent: Vec<f32> = {
        let (s, wt, _, _) = levels.last().unwrap();
        vec![if wt[0] > 0.0 { s[0] / wt[0] } else { 0.0 }]
    };
    for li in (0..levels.len() - 1).rev() {
        let (s, wt, lw, lh) = &levels[li];
        let pw = levels[li + 1].2;
        let mut cur = vec![0.0f32; lw * lh];
        for y in 0..*lh {
            for x in 0..*lw {
                let i = y * lw + x;
                cur[i] = if wt[i] > 0.0 { s[i] / wt[i] } else { parent[(y / 2) * pw + x / 2] };
            }
        }
        parent = cur;
    }
    // Keep the original valid values exactly.
    parent.iter_mut().zip(data).for_each(|(p, &d)| {
        if !d.is_nan() {
            *p = d
        }
    });
    parent
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holes_take_their_surroundings() {
        let (w, h) = (16, 12);
        let mut d = DepthImage::from_raw(w, h, vec![0.8; w * h]);
        for y in 4..8 {
            for x in 5..11 {
                d.data[y * w + x] = f32::NAN;
            }
        }
        assert!(inpaint(&mut d));
        assert_eq!(d.holes(), 0);
        assert!(d.data.iter().all(|v| (v - 0.8).abs() < 1e-6));
    }

    #[test]
    fn valid_pixels_are_untouched_and_fill_is_bounded() {
        let (w, h) = (20, 20);
        let data: Vec<f32> =
            (0..w * h).map(|i| if i % 7 == 0 { f32::NAN } else { 0.5 + (i % w) as f32 * 0.01 }).collect();
        let mut d = DepthImage::from_raw(w, h, data.clone());
        inpaint(&mut d);
        for (a, b) in data.iter().zip(&d.data) {
            if !a.is_nan() {
                assert_eq!(a, b);
            } else {
                assert!((0.5..=0.7).contains(b), "{b}");
            }
        }
    }

    #[test]
    fn all_holes_reports_failure() {
        let mut d = DepthImage::from_raw(3, 3, vec![f32::NAN; 9]);
        assert!(!inpaint(&mut d));
        assert!(d.data.iter().all(|&v| v == 0.0));
    }
}
