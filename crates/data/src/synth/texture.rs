//! Surface colours and textures of synthetic objects: seeded value noise, stripes and
//! checks, and random colours.

use gtpcl_grasp::shape::Texture;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

pub(super) fn hash_unit(x: i64, y: i64, seed: u64) -> f64 {
    let mut h = seed
        ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    h = h.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in `[0, 1]` with features of `scale` pixels.
pub(super) fn value_noise(x: f64, y: f64, scale: f64, seed: u64) -> f64 {
    let (fx, fy) = (x / scale, y / scale);
    let (ix, iy) = (fx.floor() as i64, fy.floor() as i64);
    let (tx, ty) = (fx - ix as f64, fy - iy as f64);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let v = |dx, dy| hash_unit(ix + dx, iy + dy, seed);
    let a = v(0, 0) + sx * (v(1, 0) - v(0, 0));
    let b = v(0, 1) + sx * (v(1, 1) - v(0, 1));
    a + sy * (b - a)
}

pub(super) fn texture_factor(t: &Texture, x: f64, y: f64, seed: u64) -> f64 {
    let fine = 0.03 * (hash_unit(x as i64, y as i64, seed ^ 7) - 0.5);
    fine + match *t {
        Texture::Plain => 1.0,
        Texture::Stripes { period, angle } => {
            let d = x * angle.cos() + y * angle.sin();
            if (d / period).rem_euclid(1.0) < 0.5 {
                1.0
            } else {
                0.78
            }
        }
        Texture::Checker { cell } => {
            let k = ((x / cell).floor() as i64 + (y / cell).floor() as i64).rem_euclid(2);
            if k == 0 {
                1.0
            } else {
                0.8
            }
        }
        Texture::Blotches { scale } => {
            0.86 + 0.1 * value_noise(x, y, scale, seed) + 0.06 * value_noise(x, y, scale / 3.0, seed ^ 1)
        }
    }
}

pub(super) fn random_texture(rng: &mut ChaCha8Rng) -> Texture {
    match rng.gen_range(0..4) {
        0 => Texture::Plain,
        1 => Texture::Stripes { period: rng.gen_range(6.0..30.0), angle: rng.gen_range(0.0..PI) },
        2 => Texture::Checker { cell: rng.gen_range(5.0..20.0) },
        _ => Texture::Blotches { scale: rng.gen_range(8.0..40.0) },
    }
}

pub(super) fn random_colour(rng: &mut ChaCha8Rng) -> [f64; 3] {
    // A saturated hue at varied brightness, so objects stand out from the table in RGB.
    let h = rng.gen_range(0.0..6.0f64);
    let (s, v) = (rng.gen_range(0.45..0.95), rng.gen_range(0.35..0.95));
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}
