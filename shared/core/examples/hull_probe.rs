//! Times the convex hull of every foreground asset of a scene GLB (and of its points thinned).
use std::time::Instant;
use zeroscene_core::physics::ConvexHull;
fn main() {
    let path = std::env::args().nth(1).unwrap_or_default();
    let bytes = std::fs::read(&path).unwrap_or_default();
    let Ok(scene) = zeroscene_core::formats::gltf::import_scene_glb(&bytes) else { return };
    heights(&scene);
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

/// Per foreground object: its lowest point's height above each horizontal support plane and the
/// camera-ray slide factor that would bring it onto that plane.
#[allow(dead_code)]
pub fn heights(scene: &zeroscene_core::scene::Scene) {
    let planes = zeroscene_core::physics::support_planes(scene);
    let (down, src) = zeroscene_core::physics::relations::gravity(&planes);
    println!("gravity {down} from {src}");
    for p in &planes {
        println!(
            "  plane {} {} n {} d {:.3} horizontal {} area {:.2}",
            p.id, p.name, p.plane.normal, p.plane.offset, p.horizontal, p.area_m2
        );
    }
    for a in scene.assets.iter().filter(|a| a.kind == zeroscene_core::scene::AssetKind::Foreground) {
        let pts: Vec<glam::Vec3> = a.mesh.positions.iter().map(|p| a.camera_from_object.transform_point(*p)).collect();
        for p in planes.iter().filter(|p| p.horizontal) {
            let (n, d) = (p.plane.normal, p.plane.offset);
            let gap = pts.iter().map(|v| (n.dot(*v) + d) / n.dot(-down)).fold(f32::INFINITY, f32::min);
            let lambda = pts.iter().filter(|v| n.dot(**v) < 0.0).map(|v| -d / n.dot(*v)).fold(f32::INFINITY, f32::min);
            println!("  {} over {}: gap {:.3} m, slide factor {:.3}", a.name, p.name, gap, lambda);
        }
    }
}
