//! Reading a parquet file with polars without letting a damaged file end the process: polars
//! panics on some damaged footers instead of returning an error, and here that panic is the
//! error. Argoverse 2 tables and bench's own result files are read through it.

use polars::prelude::*;
use polars_io::prelude::{ParallelStrategy, ParquetReader, SerReader};

/// Why a parquet file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ParquetError {
    /// polars returned an error.
    #[error("not a readable parquet file: {0}")]
    Unreadable(#[from] PolarsError),
    /// polars panicked on the file's metadata.
    #[error("not a readable parquet file (its metadata is damaged)")]
    DamagedMetadata,
}

/// Reads `file` whole, or only the `columns` named; the error says what polars found wrong.
pub fn read(file: std::fs::File, columns: Option<&[&str]>) -> Result<DataFrame, ParquetError> {
    let columns = columns.map(|c| c.iter().map(|n| n.to_string()).collect());
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        ParquetReader::new(file).with_columns(columns).read_parallel(ParallelStrategy::None).finish()
    })) {
        Ok(result) => Ok(result?),
        Err(_) => Err(ParquetError::DamagedMetadata),
    }
}
