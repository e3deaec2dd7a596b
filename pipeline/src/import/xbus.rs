//! Importer for the `xbus` format.

use std::path::Path;

use super::{ImportError, Imported};

pub fn import(input: &Path) -> Result<Imported, ImportError> {
    Err(ImportError::Bad {
        path: input.to_path_buf(),
        at: "format".into(),
        what: "the xbus importer is not built yet".into(),
    })
}
