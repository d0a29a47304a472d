//! Times the convex hull of every foreground asset of a scene GLB (and of its points thinned).
use std::time::Instant;
use zeroscene_core::physics::ConvexHull;
fn main() {
    let path = std::env::args().nth(1).unwrap_or_default();
    let bytes = std::fs::read(&path).unwrap_or_default();
    let Ok(scene) = zeroscene_core::formats::gltf::import_scene_glb(&bytes) else { return };
    for a in &scene.assets {
        let pts: Vec<glam::Vec3> = a.mesh.positions.iter().map(|p| a.camera_from_object.transform_point(*p)).collect();
        let t = Instant::now();
        let h = ConvexHull::from_points(&pts);
        println!(
            "{} {:?}: {} pts -> {:?} verts, {:?} tris, {:.3} s",
            a.name,
            a.kind,
            pts.len(),
            h.as_ref().map(|h| h.vertices.len()),
            h.as_ref().map(|h| h.triangles.len()),
            t.elapsed().as_secs_f64()
        );
        if let Some(h) = &h {
            let (lo, hi) = zeroscene_core::geom::mesh::bounds_of(&h.vertices).unwrap_or_default();
            let mut z: Vec<f32> = pts.iter().map(|p| p.z).collect();
            z.sort_by(f32::total_cmp);
            let q = |f: f32| z[((z.len() - 1) as f32 * f) as usize];
            println!(
                "   hull bounds {lo} .. {hi}, volume {:.4} m3; depth z quantiles 0/1/50/99/100%: {:.3} {:.3} {:.3} {:.3} {:.3}",
                h.mass_properties().volume,
                q(0.0), q(0.01), q(0.5), q(0.99), q(1.0)
            );
        }
    }
}
