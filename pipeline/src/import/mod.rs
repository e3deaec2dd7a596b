//! Importers: other recording formats read as they are and turned into
//! recording-v1 records, in time order. `altifuse import` writes them out;
//! the acquire stage can replay them directly.

pub mod coremotion;
pub mod ipin;
pub mod mtmanager;
pub mod phyphox;
pub mod xbus;

use std::path::{Path, PathBuf};

use crate::recording::Record;

/// The formats `altifuse import --from` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Ipin,
    Phyphox,
    Coremotion,
    Xbus,
    Mtmanager,
}

impl Format {
    pub const ALL: [Format; 5] = [
        Format::Ipin,
        Format::Phyphox,
        Format::Coremotion,
        Format::Xbus,
        Format::Mtmanager,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Format::Ipin => "ipin",
            Format::Phyphox => "phyphox",
            Format::Coremotion => "coremotion",
            Format::Xbus => "xbus",
            Format::Mtmanager => "mtmanager",
        }
    }

    pub fn from_name(name: &str) -> Option<Format> {
        Format::ALL.into_iter().find(|f| f.name() == name)
    }
}

/// What an importer produced.
#[derive(Debug, Clone, Default)]
pub struct Imported {
    /// Records in non-decreasing time order.
    pub records: Vec<Record>,
    /// Provenance and anything worth telling the user (written as comments).
    pub notes: Vec<String>,
}

/// An input that could not be imported: names the file and where in it.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// `at` is "line N", "byte N", or a field name.
    #[error("{}: {at}: {what}", path.display())]
    Bad {
        path: PathBuf,
        at: String,
        what: String,
    },
}

/// Imports `input` (a file, or a folder for multi-file formats).
pub fn import(format: Format, input: &Path) -> Result<Imported, ImportError> {
    match format {
        Format::Ipin => ipin::import(input),
        Format::Phyphox => phyphox::import(input),
        Format::Coremotion => coremotion::import(input),
        Format::Xbus => xbus::import(input),
        Format::Mtmanager => mtmanager::import(input),
    }
}
