//! Rendering a scene: the height map, Lambertian shading with soft shadows, perfect and
//! stereo-like depth, and the object mask.

use super::texture::{hash_unit, texture_factor, value_noise};
use super::Scene;
use crate::image::{DepthImage, GrayImage, RgbImage};
use gtpcl_grasp::shape::Texture;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The images of a rendered scene.
#[derive(Debug, Clone)]
pub struct Rendered {
    /// RGB.
    pub rgb: RgbImage,
    /// Perfect depth, m.
    pub depth: DepthImage,
    /// Stereo-like depth, m, NaN holes.
    pub stereo: DepthImage,
    /// Object mask (255 on objects).
    pub mask: GrayImage,
    /// Height above the table, mm.
    pub heights: Vec<f32>,
}

/// Box blur of radius `r` (three passes approximate a Gaussian), in O(pixels).
fn box_blur(v: &mut [f32], w: usize, h: usize, r: usize) {
    let mut tmp = vec![0.0f32; v.len()];
    for _ in 0..3 {
        for y in 0..h {
            let row = &v[y * w..(y + 1) * w];
            let mut acc: f32 = row[..r.min(w)].iter().sum();
            for x in 0..w {
                if x + r < w {
                    acc += row[x + r];
                }
                if x > r {
                    acc -= row[x - r - 1];
                }
                let n = (x + r).min(w - 1) - x.saturating_sub(r) + 1;
                tmp[y * w + x] = acc / n as f32;
            }
        }
        for x in 0..w {
            let mut acc: f32 = (0..r.min(h)).map(|y| tmp[y * w + x]).sum();
            for y in 0..h {
                if y + r < h {
                    acc += tmp[(y + r) * w + x];
                }
                if y > r {
                    acc -= tmp[(y - r - 1) * w + x];
                }
                let n = (y + r).min(h - 1) - y.saturating_sub(r) + 1;
                v[y * w + x] = acc / n as f32;
            }
        }
    }
}

/// The height map (mm above the table) of a scene, and which object owns each pixel
/// (`u8::MAX` for the table): what the trial needs, without the rest of rendering.
pub fn height_map(scene: &Scene) -> (Vec<f32>, Vec<u8>) {
    let n = scene.size;
    let mut heights = vec![0.0f32; n * n];
    let mut owner = vec![u8::MAX; n * n];
    for o in &scene.objects {
        let b = o.bounds();
        let (x0, y0) = (b[0].floor().max(0.0) as usize, b[1].floor().max(0.0) as usize);
        let (x1, y1) = ((b[2].ceil() as usize).min(n - 1), (b[3].ceil() as usize).min(n - 1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                if let Some(h) = o.height_at([x as f64, y as f64]) {
                    let i = y * n + x;
                    if h as f32 > heights[i] || owner[i] == u8::MAX {
                        heights[i] = heights[i].max(h as f32);
                        owner[i] = o.id as u8;
                    }
                }
            }
        }
    }
    (heights, owner)
}

/// Renders a scene.
pub fn render(scene: &Scene) -> Rendered {
    let n = scene.size;
    let (heights, owner) = height_map(scene);
    // Depth: table plane minus heights.
    let c = (n as f64 - 1.0) / 2.0;
    let table = |x: usize, y: usize| {
        scene.table_depth_m
            + scene.tilt_m_per_px[0] * (x as f64 - c)
            + scene.tilt_m_per_px[1] * (y as f64 - c)
    };
    let mut depth = vec![0.0f32; n * n];
    for y in 0..n {
        for x in 0..n {
            depth[y * n + x] = (table(x, y) - heights[y * n + x] as f64 / 1000.0) as f32;
        }
    }
    // Shading from a bevelled (blurred) height map; soft shadows from a shifted blur.
    let mut bevel = heights.clone();
    box_blur(&mut bevel, n, n, (n / 340).max(1));
    let mut shadow: Vec<f32> = owner.iter().map(|&o| if o == u8::MAX { 0.0 } else { 1.0 }).collect();
    box_blur(&mut shadow, n, n, (n / 80).max(1));
    let l = scene.light;
    let (sx, sy) = ((-l[0] * n as f64 / 60.0) as i64, (l[1] * n as f64 / 60.0) as i64);
    let mmpp = scene.mm_per_px as f32;
    let mut rgb = RgbImage::new(n, n);
    let tex_seed = scene.seed ^ 0xA5A5;
    // The lab look's highlights: the half vector between the light and the camera (z).
    let ll = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    let half = {
        let v = [l[0] / ll, l[1] / ll, l[2] / ll + 1.0];
        let m = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / m)
    };
    let backdrop_texture = Texture::Blotches { scale: 90.0 };
    for y in 0..n {
        for x in 0..n {
            let i = y * n + x;
            let (xm, xp) = (x.saturating_sub(1), (x + 1).min(n - 1));
            let (ym, yp) = (y.saturating_sub(1), (y + 1).min(n - 1));
            let gx = (bevel[y * n + xp] - bevel[y * n + xm]) / (2.0 * mmpp);
            let gy = (bevel[yp * n + x] - bevel[ym * n + x]) / (2.0 * mmpp);
            // Normal of z = h(x, y) with image y down: (−∂h/∂x, +∂h/∂y, 1) in (x right, y up, z).
            let nv = [-gx as f64, gy as f64, 1.0];
            let nl = (nv[0] * nv[0] + nv[1] * nv[1] + 1.0).sqrt();
            let lambert = ((nv[0] * l[0] + nv[1] * l[1] + nv[2] * l[2]) / nl).max(0.0);
            let look = scene.look.as_ref();
            let (base, tex) = match owner[i] {
                u8::MAX => match look.and_then(|k| k.backdrop).filter(|b| b.covers(x as f64, y as f64, n)) {
                    Some(b) => (b.colour, &backdrop_texture),
                    None => (scene.table_colour, &scene.table_texture),
                },
                k => (scene.objects[k as usize].colour, &scene.objects[k as usize].texture),
            };
            let mut shade = 0.35 + 0.65 * lambert / l[2].max(0.3);
            if owner[i] == u8::MAX {
                let (qx, qy) =
                    ((x as i64 - sx).clamp(0, n as i64 - 1), (y as i64 - sy).clamp(0, n as i64 - 1));
                shade *= 1.0 - 0.45 * shadow[qy as usize * n + qx as usize] as f64;
            }
            let f = texture_factor(tex, x as f64, y as f64, tex_seed.wrapping_add(owner[i] as u64)) * shade;
            let px = match look {
                None => [0, 1, 2].map(|k| (255.0 * (base[k] * f).clamp(0.0, 1.0)).round() as u8),
                Some(look) => {
                    let spec = match owner[i] {
                        u8::MAX => 0.0,
                        k => {
                            let nh = (nv[0] * half[0] + nv[1] * half[1] + half[2]) / nl;
                            look.gloss[k as usize] * nh.max(0.0).powf(look.shininess[k as usize])
                        }
                    };
                    [0, 1, 2].map(|k| {
                        // Three uniforms: zero mean, unit variance, deterministic per pixel.
                        let u =
                            |salt: u64| hash_unit(x as i64, y as i64, scene.seed ^ salt ^ ((k as u64) << 8));
                        let noise = 2.0 * (u(21) + u(22) + u(23) - 1.5) * look.noise / 255.0;
                        let v = (base[k] * f + spec) * look.exposure * look.white_balance[k] + noise;
                        (255.0 * v.clamp(0.0, 1.0)).round() as u8
                    })
                }
            };
            rgb.data[3 * i..3 * i + 3].copy_from_slice(&px);
        }
    }
    // Stereo: noise plus holes at depth edges and in a few blobs.
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed ^ 0x5151);
    let mut stereo = depth.clone();
    let blobs: Vec<(f64, f64, f64)> = (0..rng.gen_range(0..4))
        .map(|_| {
            (
                rng.gen_range(0.0..n as f64),
                rng.gen_range(0.0..n as f64),
                rng.gen_range(4.0..20.0) * n as f64 / 1024.0,
            )
        })
        .collect();
    for y in 0..n {
        for x in 0..n {
            let i = y * n + x;
            let edge = x > 0 && y > 0 && {
                let d = |j: usize| (heights[i] - heights[j]).abs();
                d(i - 1).max(d(i - n)) > 8.0
            };
            let noise = 0.0008 * (hash_unit(x as i64, y as i64, scene.seed ^ 3) - 0.5)
                + 0.0015 * (value_noise(x as f64, y as f64, 24.0, scene.seed ^ 9) - 0.5);
            let in_blob = blobs.iter().any(|&(bx, by, r)| (x as f64 - bx).hypot(y as f64 - by) < r);
            stereo[i] = if (edge && hash_unit(x as i64, y as i64, scene.seed ^ 11) < 0.7) || in_blob {
                f32::NAN
            } else {
                depth[i] + noise as f32
            };
        }
    }
    let mask = owner.iter().map(|&o| if o == u8::MAX { 0 } else { 255 }).collect();
    Rendered {
        rgb,
        depth: DepthImage::from_raw(n, n, depth),
        stereo: DepthImage::from_raw(n, n, stereo),
        mask: GrayImage::from_raw(n, n, mask),
        heights,
    }
}
