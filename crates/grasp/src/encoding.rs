//! The one home of every constant that turns grasps into maps and back (SPEC §3, §7).
//!
//! The target maker (`gtpcl-data`) encodes with these functions and the decoder
//! ([`crate::postprocess`]) decodes with them, so the two can never disagree (the classic
//! bug of the reference code: a width scale of 150 in one file and 112 in another).

/// Side of the square network input, in pixels.
pub const INPUT_SIZE: usize = 224;

/// Width maps hold `opening / WIDTH_SCALE`, clipped to `[0, 1]`.
pub const WIDTH_SCALE: f32 = 150.0;

/// Angles are regressed as `cos(ANGLE_MULTIPLIER·θ)`, `sin(ANGLE_MULTIPLIER·θ)`, which
/// makes θ and θ + π (the same parallel-jaw grasp) one value.
pub const ANGLE_MULTIPLIER: f32 = 2.0;

/// Targets are drawn from the middle part of each rectangle: this fraction of its
/// opening length, full jaw size, same centre and angle.
pub const TARGET_OPENING_FRACTION: f64 = 1.0 / 3.0;

/// A decoded grasp's jaw size as a fraction of its opening (`W = L/2`).
pub const PREDICTED_JAW_RATIO: f64 = 0.5;

/// `(cos 2θ, sin 2θ)` of a grasp angle.
pub fn encode_angle(theta: f32) -> (f32, f32) {
    let (s, c) = (ANGLE_MULTIPLIER * theta).sin_cos();
    (c, s)
}

/// The grasp angle `½·atan2(sin, cos)`, in `[−π/2, π/2]`.
pub fn decode_angle(cos: f32, sin: f32) -> f32 {
    sin.atan2(cos) / ANGLE_MULTIPLIER
}

/// Width-map value of an opening in pixels: `opening / 150`, clipped to `[0, 1]`.
pub fn encode_width(opening_px: f32) -> f32 {
    (opening_px / WIDTH_SCALE).clamp(0.0, 1.0)
}

/// Opening in pixels of a width-map value.
pub fn decode_width(value: f32) -> f32 {
    value * WIDTH_SCALE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_round_trip_and_symmetry() {
        for deg in [-89.0f32, -45.0, 0.0, 30.0, 89.0] {
            let t = deg.to_radians();
            let (c, s) = encode_angle(t);
            assert!((decode_angle(c, s) - t).abs() < 1e-5);
            let (c2, s2) = encode_angle(t + std::f32::consts::PI);
            assert!((c - c2).abs() < 1e-5 && (s - s2).abs() < 1e-5);
        }
    }

    #[test]
    fn width_is_clipped() {
        assert_eq!(encode_width(75.0), 0.5);
        assert_eq!(encode_width(300.0), 1.0);
        assert_eq!(decode_width(encode_width(60.0)), 60.0);
    }
}
