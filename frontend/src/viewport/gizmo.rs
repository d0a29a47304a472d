//! Line geometry drawn with the scene: the grid with the world axes under it, and the gizmo
//! handles of the selected asset.

use glam::Vec3;
use zeroscene_core::scene::edit::GizmoMode;
use zeroscene_gpu::gpu_types::LineVertex;

const GRID_RGBA: [f32; 4] = [0.23, 0.25, 0.30, 1.0];
const AXIS_RGBA: [[f32; 4]; 3] = [[0.92, 0.25, 0.25, 1.0], [0.35, 0.85, 0.35, 1.0], [0.3, 0.5, 1.0, 1.0]];

/// A grid of `2 * HALF_LINES + 1` lines each way in the world xz plane at the bottom of
/// `bounds`, with a spacing of a power of ten fitted to the scene size, and the x/y/z axes at
/// its centre.
pub(super) fn grid_lines((lo, hi): (Vec3, Vec3)) -> Vec<LineVertex> {
    const HALF_LINES: i32 = 10;
    let size = (hi - lo).max_element().max(1e-3);
    let step = 10f32.powf((size / 4.0).log10().floor());
    let centre =
        Vec3::new(((lo.x + hi.x) * 0.5 / step).round() * step, lo.y, ((lo.z + hi.z) * 0.5 / step).round() * step);
    let extent = HALF_LINES as f32 * step;
    let v = |p: Vec3, color: [f32; 4]| LineVertex { position_in_world: p.to_array(), color };
    let mut out = Vec::new();
    for i in -HALF_LINES..=HALF_LINES {
        let o = i as f32 * step;
        out.push(v(centre + Vec3::new(o, 0.0, -extent), GRID_RGBA));
        out.push(v(centre + Vec3::new(o, 0.0, extent), GRID_RGBA));
        out.push(v(centre + Vec3::new(-extent, 0.0, o), GRID_RGBA));
        out.push(v(centre + Vec3::new(extent, 0.0, o), GRID_RGBA));
    }
    for (k, axis) in [Vec3::X, Vec3::Y, Vec3::Z].into_iter().enumerate() {
        out.push(v(centre, AXIS_RGBA[k]));
        out.push(v(centre + 2.0 * step * axis, AXIS_RGBA[k]));
    }
    out
}

/// Gizmo handles around pivot `c` (world frame) for an object of bounding radius `r`: the
/// three axes (the active one bright and longer), an arrow head (move), a ring (rotate) or a
/// square (scale) on the active axis.
pub(super) fn gizmo_handles(c: Vec3, r: f32, mode: GizmoMode, active: char) -> Vec<LineVertex> {
    let mut out = Vec::new();
    let mut line = |a: Vec3, b: Vec3, color: [f32; 4]| {
        out.push(LineVertex { position_in_world: a.to_array(), color });
        out.push(LineVertex { position_in_world: b.to_array(), color });
    };
    let axes = [('x', Vec3::X), ('y', Vec3::Y), ('z', Vec3::Z)];
    for (k, &(name, axis)) in axes.iter().enumerate() {
        let on = name == active;
        let color = if on { AXIS_RGBA[k] } else { AXIS_RGBA[k].map(|v| v * 0.55) };
        let length = if on { 1.5 * r } else { 1.1 * r };
        let back = if on { length } else { 0.0 };
        line(c - back * axis, c + length * axis, color);
        if !on {
            continue;
        }
        // Two directions perpendicular to the axis.
        let u = axis.any_orthonormal_vector();
        let w = axis.cross(u);
        let tip = c + length * axis;
        match mode {
            GizmoMode::Translate => {
                let head = 0.18 * r;
                for d in [u, -u, w, -w] {
                    line(tip, tip - head * axis + 0.5 * head * d, color);
                }
            }
            GizmoMode::Rotate => {
                const SEGMENTS: usize = 48;
                let ring = 1.1 * r;
                let at = |i: usize| {
                    let t = i as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
                    c + ring * (t.cos() * u + t.sin() * w)
                };
                for i in 0..SEGMENTS {
                    line(at(i), at(i + 1), color);
                }
            }
            GizmoMode::Scale => {
                let h = 0.08 * r;
                let corners = [u + w, u - w, -u - w, -u + w].map(|d| tip + h * d);
                for i in 0..4 {
                    line(corners[i], corners[(i + 1) % 4], color);
                }
            }
        }
    }
    out
}
