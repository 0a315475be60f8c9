//! The paper's pose and focal-length metrics (no GPU, no I/O).
