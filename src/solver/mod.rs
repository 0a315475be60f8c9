//! Stage 2 of GP2C: pose and focal length from 2D-3D correspondences (no GPU, no I/O).
