//! Tables linked into a binary: [`include_table!`](crate::include_table) aligns
//! `include_bytes!` data to 64 bytes ([`Aligned64`]) so that [`Table::parse`](super::Table::parse)
//! can view its payload in place. `no_std`.

/// Bytes aligned to 64, so that an `include_bytes!` table's payload can be viewed in
/// place. Made by [`include_table!`].
#[repr(C, align(64))]
pub struct Aligned64<B: ?Sized>(pub B);

/// `include_bytes!` a table with its start aligned to 64 bytes: `&'static [u8]` that
/// [`Table::parse`] can view zero-copy.
///
/// ```ignore
/// static REMAP: &[u8] = f2m_runtime::include_table!("../tables/remap.f2mt");
/// ```
#[macro_export]
macro_rules! include_table {
    ($path:expr) => {{
        static ALIGNED: &$crate::table::Aligned64<[u8]> =
            &$crate::table::Aligned64(*include_bytes!($path));
        &ALIGNED.0
    }};
}
