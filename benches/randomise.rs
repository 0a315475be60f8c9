//! Domain randomisation on the CPU at 512 x 512: decoding a 12-megapixel JPEG background photo
//! and downscaling it for the cache, one cached crop resampled to the output, blur and noise.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use image::{Rgb, RgbImage};
use synth::generate::BackgroundPhotos;
use synth::generate::effects::{blur_and_noise, crop_fractions, resample_crop};
use synth::scene::{PhotoCrop, SensorNoise};

/// The benchmarked output side, pixels.
const SIDE_PX: u32 = 512;
/// The photo: a 12-megapixel camera frame.
const PHOTO_PX: (u32, u32) = (4000, 3000);
/// The largest zoom the cache prepares for.
const MAX_ZOOM: f64 = 2.0;

/// A photo-like test image: smooth colour ramps with fine texture, so JPEG has work to do.
fn photo() -> RgbImage {
    RgbImage::from_fn(PHOTO_PX.0, PHOTO_PX.1, |x, y| {
        let t = ((x * 7 + y * 13) % 17) as u8;
        Rgb([
            (x / 16 % 256) as u8 ^ t,
            (y / 12 % 256) as u8,
            ((x + y) / 28 % 256) as u8 ^ (t << 2),
        ])
    })
}

fn randomise(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("synth-bench-photos-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    photo().save(dir.join("photo.jpg")).expect("save jpeg");
    let crop = PhotoCrop {
        index: 0,
        zoom: 1.5,
        position: [0.3, 0.6],
        mirrored: true,
    };
    let path = dir.join("photo.jpg");
    c.bench_function("jpeg decode alone", |b| {
        b.iter(|| black_box(image::open(&path).expect("decode").into_rgb8()))
    });
    let decoded = image::open(&path).expect("decode").into_rgb8();
    c.bench_function("triangle downscale without the box step", |b| {
        b.iter(|| {
            black_box(image::imageops::resize(
                &decoded,
                1366,
                1024,
                image::imageops::FilterType::Triangle,
            ))
        })
    });
    // A cache budget of 0 decodes the file on every render: the cost of a cache miss.
    let uncached = BackgroundPhotos::open(&dir, 0).expect("open");
    c.bench_function("photo decode + downscale + crop (cache miss)", |b| {
        b.iter(|| {
            black_box(
                uncached
                    .render(&crop, SIDE_PX, SIDE_PX, MAX_ZOOM)
                    .expect("render"),
            )
        })
    });
    let cached = BackgroundPhotos::open(&dir, u64::MAX).expect("open");
    c.bench_function("photo crop from the cache", |b| {
        b.iter(|| {
            black_box(
                cached
                    .render(&crop, SIDE_PX, SIDE_PX, MAX_ZOOM)
                    .expect("render"),
            )
        })
    });
    let small = RgbImage::from_fn(1024, 768, |x, y| Rgb([x as u8, y as u8, (x ^ y) as u8]));
    let fractions = crop_fractions(1024, 768, SIDE_PX, SIDE_PX, 1.5, [0.3, 0.6]);
    c.bench_function("bilinear crop resample", |b| {
        b.iter(|| black_box(resample_crop(&small, fractions, false, SIDE_PX, SIDE_PX)))
    });
    let rgb = resample_crop(&small, fractions, false, SIDE_PX, SIDE_PX).into_raw();
    c.bench_function("blur sigma 1.2 px", |b| {
        b.iter(|| {
            let mut image = rgb.clone();
            blur_and_noise(&mut image, SIDE_PX, SIDE_PX, Some(1.2), None);
            black_box(image)
        })
    });
    let noise = SensorNoise {
        sigma: 0.02,
        seed: 1,
    };
    c.bench_function("noise sigma 0.02", |b| {
        b.iter(|| {
            let mut image = rgb.clone();
            blur_and_noise(&mut image, SIDE_PX, SIDE_PX, None, Some(noise));
            black_box(image)
        })
    });
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = randomise
}
criterion_main!(benches);
