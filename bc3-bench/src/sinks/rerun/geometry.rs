//! MuJoCo geoms as Rerun shapes: static, in their body's frame (the body poses move them).

use anyhow::Result;
use bc3_core::{GeomKind, GeomShape};
use glam::{DQuat, DVec3};
use rerun::RecordingStream;

/// One geom as a static shape in its body's frame.
pub(super) fn log_geom(rec: &RecordingStream, entity: &str, g: &GeomShape) -> Result<()> {
    let f = |v: [f64; 3]| v.map(|x| x as f32);
    let colour = rerun::Color::from_unmultiplied_rgba(
        (g.rgba[0] * 255.0) as u8,
        (g.rgba[1] * 255.0) as u8,
        (g.rgba[2] * 255.0) as u8,
        255,
    );
    let quat = rerun::Quaternion::from_wxyz(g.quat.map(|v| v as f32));
    match g.kind {
        GeomKind::Plane => {
            // A patch of the (often 40 m) floor, so that the viewer's camera frames the robot.
            let hx = if g.size[0] > 0.0 { g.size[0].min(4.0) } else { 4.0 };
            let hy = if g.size[1] > 0.0 { g.size[1].min(4.0) } else { 4.0 };
            rec.log_static(
                entity,
                &rerun::Boxes3D::from_centers_and_half_sizes([f(g.pos)], [[hx as f32, hy as f32, 0.001]])
                    .with_quaternions([quat])
                    .with_colors([rerun::Color::from_rgb(200, 200, 210)])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
        GeomKind::Box | GeomKind::Other => {
            rec.log_static(
                entity,
                &rerun::Boxes3D::from_centers_and_half_sizes([f(g.pos)], [f(g.size)])
                    .with_quaternions([quat])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
        GeomKind::Sphere | GeomKind::Ellipsoid => {
            let half = if g.kind == GeomKind::Sphere {
                [g.size[0]; 3]
            } else {
                g.size
            };
            rec.log_static(
                entity,
                &rerun::Ellipsoids3D::from_centers_and_half_sizes([f(g.pos)], [f(half)])
                    .with_quaternions([quat])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
        GeomKind::Capsule => {
            // Rerun's capsule runs from its origin along +z; MuJoCo's is centred on `pos`.
            let half = g.size[1];
            let [w, x, y, z] = g.quat;
            let base = DVec3::from(g.pos) + DQuat::from_xyzw(x, y, z, w) * DVec3::new(0.0, 0.0, -half);
            rec.log_static(
                entity,
                &rerun::Capsules3D::from_lengths_and_radii([(2.0 * half) as f32], [g.size[0] as f32])
                    .with_translations([f(base.to_array())])
                    .with_quaternions([quat])
                    .with_colors([colour]),
            )?;
        }
        GeomKind::Cylinder => {
            rec.log_static(
                entity,
                &rerun::Cylinders3D::from_lengths_and_radii([(2.0 * g.size[1]) as f32], [g.size[0] as f32])
                    .with_centers([f(g.pos)])
                    .with_quaternions([quat])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
    }
    Ok(())
}
