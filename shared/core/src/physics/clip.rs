//! Cutting a closed mesh with a plane and capping the cut, so the mesh stays closed: how the
//! hidden, guessed part of a generated mesh yields to its support or a neighbour.
//!
//! Triangles wholly on the kept side stay; straddling ones are split at the plane (positions,
//! normals, UVs and colours interpolated; an edge cut once is shared by both its triangles, so
//! no crack opens); the cut edges are chained into loops and each loop is closed by a fan
//! around its centroid (the cap faces the removed side; its UVs and colours are the loop's
//! mean, so it takes the object's own colours). Fans are exact for star-shaped sections, which
//! the sections of relief meshes along a plane are in practice; other sections still close the
//! mesh, with overlapping cap triangles.

use crate::geom::mesh::Mesh;
use glam::{Vec2, Vec3};
use std::collections::HashMap;

/// `mesh` cut by the plane `n . p + d = 0`, keeping `n . p + d >= 0`; `None` when nothing is
/// cut (the mesh is wholly on the kept side) or nothing is left.
pub fn clip_mesh(mesh: &Mesh, n: Vec3, d: f32) -> Option<Mesh> {
    let sd: Vec<f32> = mesh.positions.iter().map(|p| n.dot(*p) + d).collect();
    let canon = weld(&mesh.positions);
    if sd.iter().all(|&s| s >= 0.0) || sd.iter().all(|&s| s < 0.0) {
        return None;
    }
    let mut out = Mesh { material: mesh.material.clone(), ..Mesh::default() };
    let has_n = mesh.normals.len() == mesh.positions.len();
    let has_uv = mesh.uvs.len() == mesh.positions.len();
    let has_c = mesh.colors.len() == mesh.positions.len();
    let mut kept: HashMap<u32, u32> = HashMap::new();
    let mut cut: HashMap<(u32, u32), u32> = HashMap::new();
    let push = |out: &mut Mesh, p: Vec3, nn: Vec3, uv: Vec2, c: [f32; 3]| -> u32 {
        out.positions.push(p);
        if has_n {
            out.normals.push(nn);
        }
        if has_uv {
            out.uvs.push(uv);
        }
        if has_c {
            out.colors.push(c);
        }
        out.positions.len() as u32 - 1
    };
    let attr = |i: u32| {
        let i = i as usize;
        (
            mesh.positions[i],
            if has_n { mesh.normals[i] } else { Vec3::ZERO },
            if has_uv { mesh.uvs[i] } else { Vec2::ZERO },
            if has_c { mesh.colors[i] } else { [0.0; 3] },
        )
    };
    let mut keep_vertex = |out: &mut Mesh, i: u32| -> u32 {
        if let Some(&k) = kept.get(&i) {
            return k;
        }
        let (p, nn, uv, c) = attr(i);
        let k = push(out, p, nn, uv, c);
        kept.insert(i, k);
        k
    };
    let mut cut_vertex = |out: &mut Mesh, a: u32, b: u32| -> u32 {
        let (ca_, cb_) = (canon[a as usize], canon[b as usize]);
        let key = (ca_.min(cb_), ca_.max(cb_));
        if let Some(&k) = cut.get(&key) {
            return k;
        }
        let (a, b) = if ca_ <= cb_ { (a, b) } else { (b, a) };
        let (sa, sb) = (sd[a as usize], sd[b as usize]);
        let t = sa / (sa - sb);
        let (pa, na, ua, ca) = attr(a);
        let (pb, nb, ub, cb) = attr(b);
        let c = [ca[0] + (cb[0] - ca[0]) * t, ca[1] + (cb[1] - ca[1]) * t, ca[2] + (cb[2] - ca[2]) * t];
        let k = push(out, pa.lerp(pb, t), na.lerp(nb, t).normalize_or_zero(), ua.lerp(ub, t), c);
        cut.insert(key, k);
        k
    };
    // Directed cut segments (from, to) of the kept part's boundary along the plane.
    let mut segments: Vec<(u32, u32)> = Vec::new();
    for t in mesh.indices.chunks_exact(3) {
        let inside = [sd[t[0] as usize] >= 0.0, sd[t[1] as usize] >= 0.0, sd[t[2] as usize] >= 0.0];
        let count = inside.iter().filter(|&&x| x).count();
        if count == 0 {
            continue;
        }
        if count == 3 {
            for &i in t {
                let k = keep_vertex(&mut out, i);
                out.indices.push(k);
            }
            continue;
        }
        // Rotate so the lone vertex (inside when count == 1, outside when count == 2) is first.
        let lone = if count == 1 { inside.iter().position(|&x| x) } else { inside.iter().position(|&x| !x) };
        let r = lone.unwrap_or(0);
        let (a, b, c) = (t[r], t[(r + 1) % 3], t[(r + 2) % 3]);
        let ab = cut_vertex(&mut out, a, b);
        let ca = cut_vertex(&mut out, c, a);
        if count == 1 {
            let ka = keep_vertex(&mut out, a);
            out.indices.extend([ka, ab, ca]);
            segments.push((ab, ca));
        } else {
            let kb = keep_vertex(&mut out, b);
            let kc = keep_vertex(&mut out, c);
            out.indices.extend([ab, kb, kc, ab, kc, ca]);
            segments.push((ca, ab));
        }
    }
    if out.indices.is_empty() {
        return None;
    }
    // Chain the segments into loops and cap each. The kept triangles run along a segment
    // (from, to), so the cap, seen from the removed side, runs it (to, from).
    let mut next: HashMap<u32, u32> = segments.iter().copied().collect();
    while let Some((&start, _)) = next.iter().next() {
        let mut ring = vec![start];
        let mut cur = start;
        while let Some(nx) = next.remove(&cur) {
            if nx == start {
                break;
            }
            ring.push(nx);
            cur = nx;
        }
        if ring.len() < 3 {
            continue;
        }
        let centre = ring.iter().map(|&i| out.positions[i as usize]).sum::<Vec3>() / ring.len() as f32;
        let uv = if has_uv {
            ring.iter().map(|&i| out.uvs[i as usize]).sum::<Vec2>() / ring.len() as f32
        } else {
            Vec2::ZERO
        };
        let c = if has_c {
            let s = ring.iter().fold([0.0f32; 3], |acc, &i| {
                let c = out.colors[i as usize];
                [acc[0] + c[0], acc[1] + c[1], acc[2] + c[2]]
            });
            s.map(|x| x / ring.len() as f32)
        } else {
            [0.0; 3]
        };
        let hub = push(&mut out, centre, -n, uv, c);
        for k in 0..ring.len() {
            let (p, q) = (ring[k], ring[(k + 1) % ring.len()]);
            out.indices.extend([hub, q, p]);
        }
    }
    Some(out)
}

/// For each vertex, the first vertex at the same position (meshes split vertices along UV seams
/// and normal creases; the cut must not open there).
/// Positions within a millionth of the mesh's extent are one.
pub(crate) fn weld(positions: &[Vec3]) -> Vec<u32> {
    let (lo, hi) = crate::geom::mesh::bounds_of(positions).unwrap_or((Vec3::ZERO, Vec3::ONE));
    let q = ((hi - lo).max_element() * 1e-6).max(f32::MIN_POSITIVE);
    let mut first: HashMap<[i64; 3], u32> = HashMap::new();
    positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = ((*p - lo) / q).round();
            *first.entry([k.x as i64, k.y as i64, k.z as i64]).or_insert(i as u32)
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::geom::hull::mass_properties;

    /// Every directed edge (between welded positions, degenerate triangles skipped) has its
    /// twin.
    fn closed(m: &Mesh) -> bool {
        let w = weld(&m.positions);
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in m.indices.chunks_exact(3) {
            let t = [w[t[0] as usize], w[t[1] as usize], w[t[2] as usize]];
            if t[0] == t[1] || t[1] == t[2] || t[2] == t[0] {
                continue;
            }
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        edges.iter().all(|(&(a, b), &c)| edges.get(&(b, a)) == Some(&c))
    }

    #[test]
    fn a_cut_sphere_stays_closed_with_the_right_volume() {
        let s = Mesh::uv_sphere(1.0, 32, 16);
        assert!(closed(&s));
        // Keep y >= 0.5: a spherical cap of height 0.5.
        let cut = clip_mesh(&s, Vec3::Y, -0.5).unwrap();
        assert!(closed(&cut));
        assert!(cut.positions.iter().all(|p| p.y >= 0.5 - 1e-5));
        let v = mass_properties(&cut.positions, &cut.indices, 1.0).volume;
        let cap = std::f32::consts::PI * 0.25 * (3.0 - 0.5) / 3.0;
        assert!((v - cap).abs() < 0.03 * cap, "{v} vs {cap}");
        assert!(clip_mesh(&s, Vec3::Y, 2.0).is_none());
    }

    #[test]
    fn a_cut_box_keeps_its_uvs_and_the_cap_faces_away() {
        let mut b = Mesh::cuboid(Vec3::ONE);
        b.uvs = b.positions.iter().map(|p| Vec2::new(p.x * 0.5 + 0.5, p.y * 0.5 + 0.5)).collect();
        let cut = clip_mesh(&b, Vec3::Y, 0.25).unwrap();
        assert!(closed(&cut));
        assert_eq!(cut.uvs.len(), cut.positions.len());
        let v = mass_properties(&cut.positions, &cut.indices, 1.0).volume;
        assert!((v - 4.0 * 1.25).abs() < 1e-3, "{v}");
    }
}
