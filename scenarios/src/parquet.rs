//! Reading a parquet file with polars without letting a damaged file end the process: polars
//! panics on some damaged footers instead of returning an error, and here that panic is the
//! error. Argoverse 2 tables and bench's own result files are read through it.

use polars::prelude::*;

/// Reads `file` whole, or only the `columns` named; the error says what polars found wrong.
pub fn read(file: std::fs::File, columns: Option<&[&str]>) -> Result<DataFrame, String> {
    let columns = columns.map(|c| c.iter().map(|n| n.to_string()).collect());
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        ParquetReader::new(file).with_columns(columns).finish()
    })) {
        Ok(Ok(df)) => Ok(df),
        Ok(Err(e)) => Err(format!("not a readable parquet file: {e}")),
        Err(_) => Err("not a readable parquet file (its metadata is damaged)".into()),
    }
}
