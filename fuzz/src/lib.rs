//! Helpers shared by the fuzz targets: turning fuzz bytes into the IPC payload types the way a
//! receiver gets them out of shared memory (any bit pattern a peer could write), and reading
//! numbers field by field from the input.
//!
//! Guarantee: [`from_bytes`] only builds types whose every field is an integer, a float or an
//! array of them (marked by [`Plain`]), for which every bit pattern is a valid value; nothing
//! here panics on any input.

use core::mem::{size_of, MaybeUninit};

use lbrgrasp_shared::msg::{
    ControllerState, GripperCommand, ObjectPose, PlannerCommand, PlannerStatus, SegmentMsg,
    VisionQuery,
};

/// A `#[repr(C)]`, `Copy` payload made only of u8/u32/u64/f64 and fixed-size arrays of them (no
/// bool, no enum, no pointer), so every byte pattern of its size is a valid value.
///
/// # Safety
/// Implement only for such types: [`from_bytes`] relies on it to build values from arbitrary
/// bytes.
pub unsafe trait Plain: Copy {}

// SAFETY (all impls below): shared/src/msg.rs and shared/src/traj.rs define these payloads as
// `#[repr(C)]` structs of u64, u32, f64 and u8/f64 arrays (FixedStr is `[u8; N]` + u32,
// Segment is u64/u32 + `[Sample; 32]` of f64 arrays); no field has invalid bit patterns.
unsafe impl Plain for VisionQuery {}
unsafe impl Plain for ObjectPose {}
unsafe impl Plain for PlannerCommand {}
unsafe impl Plain for PlannerStatus {}
unsafe impl Plain for SegmentMsg {}
unsafe impl Plain for ControllerState {}
unsafe impl Plain for GripperCommand {}

/// The payload whose bytes start with `data` (zero-filled when `data` is shorter than the type,
/// the rest of `data` ignored when longer), as a subscriber would see a sample some peer wrote.
pub fn from_bytes<T: Plain>(data: &[u8]) -> T {
    let mut v = MaybeUninit::<T>::zeroed();
    let n = data.len().min(size_of::<T>());
    // SAFETY: `v` is a zero-initialised allocation of `size_of::<T>()` bytes and `n` does not
    // exceed it or `data.len()`; the regions cannot overlap (`v` is a fresh local). After the
    // copy every byte is initialised, and by `Plain` every bit pattern is a valid `T`.
    unsafe {
        core::ptr::copy_nonoverlapping(data.as_ptr(), v.as_mut_ptr().cast::<u8>(), n);
        v.assume_init()
    }
}

/// Reads little-endian numbers from the fuzz input; past its end every read returns zero, so a
/// short input is still a complete (mostly zero) test case.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    data: &'a [u8],
}

impl<'a> Reader<'a> {
    /// A reader over `data`.
    pub fn new(data: &'a [u8]) -> Self {
        Self { data }
    }

    /// Bytes not read yet.
    pub fn rest(&self) -> &'a [u8] {
        self.data
    }

    /// Whether everything was read.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Takes up to `n` bytes.
    pub fn take(&mut self, n: usize) -> &'a [u8] {
        let (head, tail) = self.data.split_at(n.min(self.data.len()));
        self.data = tail;
        head
    }

    fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        for (d, s) in a.iter_mut().zip(self.take(N)) {
            *d = *s;
        }
        a
    }

    /// One byte.
    pub fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }

    /// A little-endian u16.
    pub fn u16_le(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }

    /// A little-endian u32.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }

    /// A little-endian u64.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.array())
    }

    /// Any f64 bit pattern (NaN, infinities and subnormals included).
    pub fn f64_bits(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }

    /// A "sensible" f64: a signed 16-bit mantissa times 2^(exponent byte mod 32 - 24), so
    /// values from about 1e-7 to 1e4 with exact zeros, the scale of joint and pose values.
    /// Exponent bytes 250..=254 give NaN, ±inf, f64::MAX and subnormals instead, so the fuzzer
    /// still reaches the non-finite paths.
    pub fn f64_scaled(&mut self) -> f64 {
        let m = f64::from(i16::from_le_bytes(self.array()));
        let e = self.u8();
        match e {
            250 => f64::NAN,
            251 => f64::INFINITY,
            252 => f64::NEG_INFINITY,
            253 => f64::MAX,
            254 => f64::MIN_POSITIVE * m,
            _ => m * 2f64.powi(i32::from(e % 32) - 24),
        }
    }
}
