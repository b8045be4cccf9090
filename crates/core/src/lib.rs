//! huprior3r-core: the vocabulary every layer shares without pulling in a GPU or a model — host
//! tensors and element types ([`HostTensor`], [`DType`]), the one seeded random generator
//! ([`Rng`]) and the one CPU-feature probe ([`cpu`]).
//!
//! Activations are always f32. Weights may be stored as f32 or f16; f16 is packed two to a u32
//! (element 2i in the low half) and unpacked with `unpack2x16float`, which needs no shader feature.

#![warn(missing_docs)]

pub mod cpu;
mod error;

pub use error::TensorError;

type Result<T> = std::result::Result<T, TensorError>;

/// Storage type of a tensor on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    /// 32-bit float.
    F32,
    /// 16-bit float, two packed per u32 word.
    F16,
}

impl DType {
    /// Bytes of a buffer that holds `n` elements (f16 rounds up to whole u32 words).
    pub fn buffer_bytes(self, n: usize) -> u64 {
        match self {
            DType::F32 => 4 * n as u64,
            DType::F16 => 4 * n.div_ceil(2) as u64,
        }
    }
    /// `f32` or `f16`.
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F16 => "f16",
        }
    }
    /// The dtype [`DType::name`] spells `s`.
    pub fn parse(s: &str) -> Result<DType> {
        match s {
            "f32" => Ok(DType::F32),
            "f16" => Ok(DType::F16),
            other => Err(TensorError::UnknownDType(other.to_string())),
        }
    }
}

/// Number of elements of a shape.
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// An f32 tensor on the host, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// `numel(shape)` values, row-major.
    pub data: Vec<f32>,
}

impl HostTensor {
    /// A tensor of `shape` holding `data`; fails when the element counts differ.
    pub fn new(shape: &[usize], data: Vec<f32>) -> Result<HostTensor> {
        if numel(shape) != data.len() {
            return Err(TensorError::ElementCount {
                shape: shape.to_vec(),
                expected: numel(shape),
                got: data.len(),
            });
        }
        Ok(HostTensor {
            shape: shape.to_vec(),
            data,
        })
    }
    /// A tensor of `shape` filled with 0.
    pub fn zeros(shape: &[usize]) -> HostTensor {
        HostTensor {
            shape: shape.to_vec(),
            data: vec![0.0; numel(shape)],
        }
    }
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// The bytes a GPU buffer of this dtype holds for this tensor.
    pub fn to_bytes(&self, dtype: DType) -> Vec<u8> {
        match dtype {
            DType::F32 => bytemuck::cast_slice(&self.data).to_vec(),
            DType::F16 => {
                let mut h: Vec<half::f16> = self.data.iter().map(|&x| half::f16::from_f32(x)).collect();
                if h.len() % 2 == 1 {
                    h.push(half::f16::ZERO);
                }
                bytemuck::cast_slice(&h).to_vec()
            }
        }
    }

    /// The values as the GPU sees them after storage in `dtype` (f16 rounding), for references.
    pub fn rounded(&self, dtype: DType) -> HostTensor {
        match dtype {
            DType::F32 => self.clone(),
            DType::F16 => HostTensor {
                shape: self.shape.clone(),
                data: self.data.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect(),
            },
        }
    }
}

/// The one deterministic generator (SplitMix64) of the project: test data, seeded random weights,
/// RANSAC and alignment sampling all draw from it, so a seed means the same stream everywhere.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// The generator with SplitMix64 state `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1) on the 2^-24 grid (the top 24 bits of one draw).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    /// Uniform in [0, 1) on the 2^-53 grid (the top 53 bits of one draw).
    pub fn uniform_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// An index in `0..n` from one draw, as `draw % n` (the slight modulo bias is part of the
    /// stream the RANSAC samplers are pinned to). `n` must not be 0.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }
    /// `n` values uniform in [lo, hi).
    pub fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.range(lo, hi)).collect()
    }
    /// A tensor of `shape` with values uniform in [lo, hi).
    pub fn tensor(&mut self, shape: &[usize], lo: f32, hi: f32) -> HostTensor {
        HostTensor {
            shape: shape.to_vec(),
            data: self.vec(numel(shape), lo, hi),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Rng;

    #[test]
    fn rng_is_splitmix64() {
        // The published SplitMix64 stream for state 0.
        let mut r = Rng::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn draws_are_views_of_one_u64() {
        let (mut a, mut b) = (Rng::new(42), Rng::new(42));
        for n in [1usize, 2, 7, 1000] {
            assert_eq!(a.below(n), (b.next_u64() % n as u64) as usize);
            assert_eq!(a.uniform_f64(), (b.next_u64() >> 11) as f64 / (1u64 << 53) as f64);
            assert_eq!(a.uniform(), (b.next_u64() >> 40) as f32 / (1u64 << 24) as f32);
        }
    }
}
