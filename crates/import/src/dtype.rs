//! Element types of PyTorch storages and the strided gather that turns a storage's
//! little-endian bytes into a contiguous tensor (floating types to f32, integers and
//! bools to i64), with every index checked against the storage before anything is read.

/// A tensor's values: floating types widened or narrowed to f32, integer and bool
/// types to i64.
#[derive(Debug, Clone, PartialEq)]
pub enum TensorData {
    /// Floating point.
    F32(Vec<f32>),
    /// Integer or bool.
    I64(Vec<i64>),
}

/// Element types of storages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// float16.
    F16,
    /// bfloat16.
    Bf16,
    /// float32.
    F32,
    /// float64.
    F64,
    /// uint8.
    U8,
    /// int8.
    I8,
    /// int16.
    I16,
    /// int32.
    I32,
    /// int64.
    I64,
    /// bool.
    Bool,
}

impl DType {
    pub(crate) fn from_storage(name: &str) -> Option<DType> {
        Some(match name.rsplit('.').next()? {
            "HalfStorage" => DType::F16,
            "BFloat16Storage" => DType::Bf16,
            "FloatStorage" => DType::F32,
            "DoubleStorage" => DType::F64,
            "ByteStorage" => DType::U8,
            "CharStorage" => DType::I8,
            "ShortStorage" => DType::I16,
            "IntStorage" => DType::I32,
            "LongStorage" => DType::I64,
            "BoolStorage" => DType::Bool,
            _ => return None,
        })
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::U8 | DType::I8 | DType::Bool => 1,
            DType::F16 | DType::Bf16 | DType::I16 => 2,
            DType::F32 | DType::I32 => 4,
            DType::F64 | DType::I64 => 8,
        }
    }

    /// The strided view `(offset, shape, strides)` of little-endian `bytes`, gathered
    /// contiguously; `None` when it reaches past the end.
    pub(crate) fn decode(
        self,
        bytes: &[u8],
        offset: usize,
        shape: &[usize],
        strides: &[usize],
        numel: usize,
    ) -> Option<TensorData> {
        let n = bytes.len() / self.size();
        let last = shape.iter().zip(strides).try_fold(offset, |a, (&d, &s)| {
            if d == 0 {
                Some(a)
            } else {
                a.checked_add((d - 1).checked_mul(s)?)
            }
        })?;
        if numel > 0 && (last >= n || numel > n) {
            return None;
        }
        let mut idx = Vec::with_capacity(numel);
        let mut counter = vec![0usize; shape.len()];
        for _ in 0..numel {
            idx.push(offset + counter.iter().zip(strides).map(|(c, s)| c * s).sum::<usize>());
            for d in (0..shape.len()).rev() {
                counter[d] += 1;
                if counter[d] < shape[d] {
                    break;
                }
                counter[d] = 0;
            }
        }
        let at = |i: usize| &bytes[i * self.size()..(i + 1) * self.size()];
        Some(match self {
            DType::F32 => TensorData::F32(
                idx.iter().map(|&i| f32::from_le_bytes(at(i).try_into().expect("4"))).collect(),
            ),
            DType::F64 => TensorData::F32(
                idx.iter().map(|&i| f64::from_le_bytes(at(i).try_into().expect("8")) as f32).collect(),
            ),
            DType::Bf16 => TensorData::F32(
                idx.iter()
                    .map(|&i| f32::from_bits((u16::from_le_bytes(at(i).try_into().expect("2")) as u32) << 16))
                    .collect(),
            ),
            DType::F16 => TensorData::F32(
                idx.iter().map(|&i| f16_to_f32(u16::from_le_bytes(at(i).try_into().expect("2")))).collect(),
            ),
            DType::U8 | DType::Bool => TensorData::I64(idx.iter().map(|&i| at(i)[0] as i64).collect()),
            DType::I8 => TensorData::I64(idx.iter().map(|&i| at(i)[0] as i8 as i64).collect()),
            DType::I16 => TensorData::I64(
                idx.iter().map(|&i| i16::from_le_bytes(at(i).try_into().expect("2")) as i64).collect(),
            ),
            DType::I32 => TensorData::I64(
                idx.iter().map(|&i| i32::from_le_bytes(at(i).try_into().expect("4")) as i64).collect(),
            ),
            DType::I64 => TensorData::I64(
                idx.iter().map(|&i| i64::from_le_bytes(at(i).try_into().expect("8"))).collect(),
            ),
        })
    }
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match exp {
        0 if frac == 0 => sign,
        0 => return if sign != 0 { -1.0 } else { 1.0 } * frac as f32 * 2f32.powi(-24),
        31 => sign | 0x7f80_0000 | (frac << 13),
        e => sign | ((e + 112) << 23) | (frac << 13),
    };
    f32::from_bits(bits)
}

pub(crate) fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1usize; shape.len()];
    for d in (0..shape.len().saturating_sub(1)).rev() {
        s[d] = s[d + 1] * shape[d + 1];
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats_and_strided_views_decode() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert!(f16_to_f32(0x7e00).is_nan());
        let bytes: Vec<u8> = (0..6).flat_map(|i| (i as f32).to_le_bytes()).collect();
        // A transposed 2×3 → 3×2 view.
        let t = DType::F32.decode(&bytes, 0, &[3, 2], &[1, 3], 6).unwrap();
        assert_eq!(t, TensorData::F32(vec![0.0, 3.0, 1.0, 4.0, 2.0, 5.0]));
        assert!(DType::F32.decode(&bytes, 1, &[2, 3], &[3, 1], 6).is_none(), "past the end");
        assert_eq!(contiguous_strides(&[2, 3, 4]), vec![12, 4, 1]);
    }
}
