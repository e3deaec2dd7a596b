//! `altifuse run`: the same stages as threads joined by crossbeam channels.
