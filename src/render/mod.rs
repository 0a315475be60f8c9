//! Headless rendering with wgpu: the only module that knows about the GPU.
