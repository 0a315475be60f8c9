//! Scene files (TOML): validated scene specifications and the samplers that draw from them.
