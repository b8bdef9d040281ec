//! A cursor over fuzz input bytes for structure-aware targets: every read succeeds (past the end
//! it yields zeros), so any byte string is a valid program of operations and a mutation of one
//! byte changes one decision.

/// Reads numbers and byte strings off the front of the input.
pub struct Input<'a> {
    data: &'a [u8],
}

impl<'a> Input<'a> {
    /// A cursor at the start of `data`.
    pub fn new(data: &'a [u8]) -> Self {
        Self { data }
    }

    /// True when every byte was read.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Bytes left.
    pub fn remaining(&self) -> usize {
        self.data.len()
    }

    /// Up to `n` bytes (fewer at the end).
    pub fn take(&mut self, n: usize) -> &'a [u8] {
        let n = n.min(self.data.len());
        let (head, tail) = self.data.split_at(n);
        self.data = tail;
        head
    }

    /// `N` bytes, zero-padded at the end.
    pub fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let b = self.take(N);
        out[..b.len()].copy_from_slice(b);
        out
    }

    /// One byte.
    pub fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }

    /// Little-endian u16.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }

    /// Little-endian u32.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }

    /// Little-endian u64.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.array())
    }

    /// One byte as a signed fraction in [-1, 1].
    pub fn unit(&mut self) -> f64 {
        (self.u8() as i8) as f64 / 127.0
    }

    /// Any f64 bit pattern (NaN, infinities and subnormals included).
    pub fn f64_bits(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }

    /// Any f32 bit pattern.
    pub fn f32_bits(&mut self) -> f32 {
        f32::from_bits(self.u32())
    }

    /// A choice in `0..n` (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        self.u8() as usize % n
    }

    /// One bit per call from a byte: true with probability 1/2.
    pub fn flag(&mut self) -> bool {
        self.u8() & 1 == 1
    }
}

/// `T` from the first `size_of::<T>()` bytes of `bytes` (zero-padded), as untrusted shared
/// memory would hold it.
///
/// # Safety
/// Every bit pattern of `size_of::<T>()` bytes must be a valid `T` (a `#[repr(C)]` struct of
/// plain integers and floats, arrays of them, and explicit padding fields).
pub unsafe fn from_bytes<T: Copy>(bytes: &[u8]) -> T {
    let size = std::mem::size_of::<T>();
    let mut buf = vec![0u8; size];
    let n = bytes.len().min(size);
    buf[..n].copy_from_slice(&bytes[..n]);
    // SAFETY: `buf` holds size_of::<T>() initialised bytes; the caller vouches that any bit
    // pattern is a valid T; read_unaligned has no alignment requirement.
    unsafe { std::ptr::read_unaligned(buf.as_ptr().cast::<T>()) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_past_the_end_yield_zeros() {
        let mut i = Input::new(&[1, 2, 3]);
        assert_eq!(i.u16(), 0x0201);
        assert_eq!(i.u32(), 3);
        assert!(i.is_empty());
        assert_eq!(i.u64(), 0);
        assert_eq!(i.take(5), &[] as &[u8]);
    }

    #[test]
    fn from_bytes_zero_pads_and_reads_unaligned() {
        let bytes = [0u8, 0x78, 0x56, 0x34, 0x12, 0xff];
        // SAFETY: any bit pattern is a u32 / [u32; 2].
        let v: u32 = unsafe { from_bytes(&bytes[1..]) };
        assert_eq!(v, 0x1234_5678);
        let w: [u32; 2] = unsafe { from_bytes(&bytes[1..]) };
        assert_eq!(w, [0x1234_5678, 0xff]);
    }
}
