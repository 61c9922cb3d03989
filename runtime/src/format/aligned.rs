//! 64-byte aligned storage for blobs linked into firmware.

/// Wraps bytes (or anything) with 64-byte alignment, so a blob embedded with
/// `include_bytes!` can be borrowed as `f32` weights and vector loads stay in one cache line.
#[repr(C, align(64))]
pub struct Aligned<T: ?Sized>(pub T);

/// Embeds a model blob with 64-byte alignment and evaluates to `&'static [u8]`:
/// `let model = Model::load(include_model!("student.odm"))?;`
#[macro_export]
macro_rules! include_model {
    ($path:expr) => {{
        static BLOB: &$crate::format::Aligned<[u8]> =
            &$crate::format::Aligned(*include_bytes!($path));
        &BLOB.0
    }};
}
