//! Importer for the `phyphox` format.

use std::path::Path;

use super::{ImportError, Imported};

pub fn import(input: &Path) -> Result<Imported, ImportError> {
    Err(ImportError::Bad {
        path: input.to_path_buf(),
        at: "format".into(),
        what: "the phyphox importer is not built yet".into(),
    })
}
