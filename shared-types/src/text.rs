//! NUL-padded UTF-8 text in fixed-size byte arrays, the one text representation of every payload
//! (shared memory holds no `String`).
//!
//! ```
//! use shared_types::text::{get_text, put_text};
//! let mut buf = [0u8; 8];
//! put_text(&mut buf, "grasp: ü and more");
//! assert_eq!(get_text(&buf), "grasp: ");
//! ```

/// Writes `text` into `dst`, NUL-padded, truncated at a character boundary so that the stored
/// bytes are always valid UTF-8.
pub fn put_text(dst: &mut [u8], text: &str) {
    dst.fill(0);
    let bytes = text.as_bytes();
    let mut n = bytes.len().min(dst.len());
    while n > 0 && !text.is_char_boundary(n) {
        n -= 1;
    }
    dst[..n].copy_from_slice(&bytes[..n]);
}

/// The text stored by [`put_text`] (up to the first NUL; invalid UTF-8 from a foreign writer is
/// replaced, never trusted).
pub fn get_text(src: &[u8]) -> String {
    let n = src.iter().position(|&c| c == 0).unwrap_or(src.len());
    String::from_utf8_lossy(&src[..n]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn any_text_round_trips_as_a_prefix_on_a_char_boundary(s in ".{0,80}", cap in 0usize..64) {
            let mut buf = vec![0xffu8; cap];
            put_text(&mut buf, &s);
            let back = get_text(&buf);
            prop_assert!(s.starts_with(&back));
            prop_assert!(back.len() <= cap);
            if s.len() <= cap && !s.contains('\0') {
                prop_assert_eq!(back, s);
            }
        }
    }
}
