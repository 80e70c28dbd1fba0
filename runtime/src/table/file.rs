//! Table files mapped read-only (`std`): [`TableFile`].

use super::{Table, TableError, TableHeader, HEADER_LEN};

/// A table file mapped read-only (std). The mapping is page-aligned, so the payload is
/// 64-byte aligned; the table is checked once at open.
pub struct TableFile {
    map: memmap2::Mmap,
    header: TableHeader,
}

/// Why a table file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum TableFileError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {source}")]
    Table { file: String, source: TableError },
}

impl TableFile {
    pub fn open(path: impl AsRef<std::path::Path>) -> Result<TableFile, TableFileError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let f = std::fs::File::open(path).map_err(|source| TableFileError::Io {
            file: file.clone(),
            source,
        })?;
        // SAFETY: the mapping is read-only; the tools write tables by rename, and the
        // device never modifies them while mapped (a file truncated underneath would
        // fault, which is the documented risk of mmap).
        let map = unsafe { memmap2::Mmap::map(&f) }.map_err(|source| TableFileError::Io {
            file: file.clone(),
            source,
        })?;
        let header = *Table::parse(&map)
            .map_err(|source| TableFileError::Table { file, source })?
            .header();
        Ok(TableFile { map, header })
    }

    pub fn header(&self) -> &TableHeader {
        &self.header
    }

    /// The checked view (no re-validation).
    pub fn table(&self) -> Table<'_> {
        Table {
            header: self.header,
            payload: self.map.get(HEADER_LEN..).unwrap_or(&[]),
        }
    }
}
