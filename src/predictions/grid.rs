//! The 28 x 28 location-field grid: the one sampler that turns a location field and a 2D box
//! into 2D-3D correspondences. `synth solve` (location-field predictions), the Stage-1
//! simulator, `synth check` and the ambiguity series all sample through it, so a simulated
//! prediction and a solved one see exactly the same pixels.

use std::collections::HashSet;

use nalgebra::{Point2, Vector3};

use super::schema::Correspondences;
use crate::geometry::Box2;

/// Side of the grid that location fields are sampled on inside the object's 2D box (the
/// paper's 28 x 28 mask resolution).
pub const LOCATION_FIELD_GRID: usize = 28;

/// A location field in memory: XYZ per pixel (row-major) and the instance mask.
#[derive(Clone, Copy, Debug)]
pub struct LocationFieldView<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Object-frame XYZ in metres per pixel, row-major, `width * height` entries.
    pub xyz: &'a [[f32; 3]],
    /// Instance id per pixel, row-major, `width * height` entries.
    pub mask: &'a [u16],
}

/// One grid cell whose centre falls on a pixel of the object with a finite location.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSample {
    /// The cell, `row * grid + column`.
    pub cell: usize,
    /// Whether it is the first sample of its pixel (a pixel yields one correspondence).
    pub first_of_pixel: bool,
    /// The pixel's centre, pixels.
    pub pixel_centre: Point2<f64>,
    /// The location field there: object-frame XYZ, metres.
    pub point: Vector3<f64>,
}

/// Every cell of a `grid x grid` lattice of cell centres inside `bbox` that falls on a pixel
/// whose mask equals `mask_value` and whose XYZ is finite, in row-major cell order. Empty when
/// the field's buffers do not match its size.
pub fn grid_samples(
    field: &LocationFieldView<'_>,
    bbox: &Box2,
    mask_value: u16,
    grid: usize,
) -> Vec<GridSample> {
    let (w, h) = (field.width, field.height);
    let mut out = Vec::new();
    if field.xyz.len() != w * h || field.mask.len() != w * h {
        return out;
    }
    let mut taken = HashSet::new();
    for j in 0..grid {
        let v = bbox.y_min + (j as f64 + 0.5) * bbox.height() / grid as f64;
        for i in 0..grid {
            let u = bbox.x_min + (i as f64 + 0.5) * bbox.width() / grid as f64;
            if !(u >= 0.0 && v >= 0.0) {
                continue;
            }
            let (col, row) = (u.floor() as usize, v.floor() as usize);
            if col >= w || row >= h {
                continue;
            }
            let index = row * w + col;
            if field.mask[index] != mask_value {
                continue;
            }
            let [x, y, z] = field.xyz[index];
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                continue;
            }
            out.push(GridSample {
                cell: j * grid + i,
                first_of_pixel: taken.insert(index),
                pixel_centre: Point2::new(col as f64 + 0.5, row as f64 + 0.5),
                point: Vector3::new(f64::from(x), f64::from(y), f64::from(z)),
            });
        }
    }
    out
}

/// Samples a location field on a `grid x grid` lattice of cell centres inside `bbox`: each sample
/// takes the pixel it falls in if the mask there equals `mask_value` and its XYZ is finite, and
/// yields the pixel centre and its XYZ (each pixel at most once).
pub fn sample_location_field(
    field: &LocationFieldView<'_>,
    bbox: &Box2,
    mask_value: u16,
    grid: usize,
) -> Correspondences {
    let (points_2d, points_3d) = grid_samples(field, bbox, mask_value, grid)
        .into_iter()
        .filter(|s| s.first_of_pixel)
        .map(|s| (s.pixel_centre, s.point))
        .unzip();
    Correspondences {
        points_3d,
        points_2d,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn location_field_sampling_takes_masked_pixel_centres() {
        // A 4 x 3 field whose XYZ encodes the pixel; the object (id 2) covers columns 1..3.
        let (w, h) = (4usize, 3usize);
        let xyz: Vec<[f32; 3]> = (0..w * h).map(|i| [i as f32, 0.0, 1.0]).collect();
        let mask: Vec<u16> = (0..w * h)
            .map(|i| if (1..3).contains(&(i % w)) { 2 } else { 0 })
            .collect();
        let view = LocationFieldView {
            width: w,
            height: h,
            xyz: &xyz,
            mask: &mask,
        };
        let c = sample_location_field(&view, &Box2::from([0.0, 0.0, 4.0, 3.0]), 2, 28);
        // Every pixel of the object once: 2 columns x 3 rows.
        assert_eq!(c.points_2d.len(), 6);
        for (p2, p3) in c.points_2d.iter().zip(&c.points_3d) {
            let (col, row) = ((p2.x - 0.5) as usize, (p2.y - 0.5) as usize);
            assert_eq!(p3.x as usize, row * w + col);
            assert!(mask[row * w + col] == 2);
        }
        assert!(
            sample_location_field(&view, &Box2::from([0.0, 0.0, 4.0, 3.0]), 7, 28)
                .points_2d
                .is_empty()
        );
    }

    #[test]
    fn a_pixel_under_several_cells_is_one_correspondence() {
        // A 2 x 2 field inside a 2 x 2 box: 28 x 28 cells fall on 4 pixels, 196 on each.
        let xyz = vec![[0.0f32, 0.0, 1.0]; 4];
        let mask = vec![1u16; 4];
        let view = LocationFieldView {
            width: 2,
            height: 2,
            xyz: &xyz,
            mask: &mask,
        };
        let samples = grid_samples(&view, &Box2::from([0.0, 0.0, 2.0, 2.0]), 1, 28);
        assert_eq!(samples.len(), 28 * 28);
        assert_eq!(samples.iter().filter(|s| s.first_of_pixel).count(), 4);
        // Buffers that disagree with the size give nothing rather than a panic.
        let short = LocationFieldView {
            xyz: &xyz[..3],
            ..view
        };
        assert!(grid_samples(&short, &Box2::from([0.0, 0.0, 2.0, 2.0]), 1, 28).is_empty());
    }
}
