//! Built-in parametric model families, one file per category.
