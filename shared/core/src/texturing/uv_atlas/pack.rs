//! Packing the charts' boxes into the unit square (skyline, or shelves for many charts).

use glam::Vec2;

/// Places boxes (width, height) on shelves of width 1 with `pad` around each; returns the
/// lower-left corners and the total height used.
pub(super) fn shelf_pack(sizes: &[Vec2], order: &[usize], pad: f32) -> (Vec<Vec2>, f32) {
    let mut corners = vec![Vec2::ZERO; sizes.len()];
    let (mut x, mut y, mut shelf_h) = (0.0f32, 0.0f32, 0.0f32);
    for &i in order {
        let w = sizes[i].x + 2.0 * pad;
        let h = sizes[i].y + 2.0 * pad;
        if x + w > 1.0 && x > 0.0 {
            y += shelf_h;
            x = 0.0;
            shelf_h = 0.0;
        }
        corners[i] = Vec2::new(x + pad, y + pad);
        x += w;
        shelf_h = shelf_h.max(h);
        if w > 1.0 {
            // A box wider than the square never fits.
            return (corners, f32::INFINITY);
        }
    }
    (corners, y + shelf_h)
}

#[allow(clippy::needless_range_loop)] // parallel per-corner arrays
/// Most charts packed with the skyline packer; above, the (linear-time) shelf packer is used.
pub const SKYLINE_MAX_CHARTS: usize = 1000;

/// Bottom-left skyline packing of boxes (width, height) into a strip of width 1, with `pad`
/// around each: each box goes where its top ends lowest (ties: leftmost). Returns the lower-left
/// corners and the height used.
pub(super) fn skyline_pack(sizes: &[Vec2], order: &[usize], pad: f32) -> (Vec<Vec2>, f32) {
    let mut corners = vec![Vec2::ZERO; sizes.len()];
    // Segments (x, y, width), left to right, covering [0, 1].
    let mut sky: Vec<(f32, f32, f32)> = vec![(0.0, 0.0, 1.0)];
    let mut top = 0.0f32;
    for &i in order {
        let (w, h) = (sizes[i].x + 2.0 * pad, sizes[i].y + 2.0 * pad);
        if w > 1.0 {
            return (corners, f32::INFINITY);
        }
        let mut best: Option<(f32, f32, usize)> = None; // (y, x, segment)
        for s in 0..sky.len() {
            let x = sky[s].0;
            if x + w > 1.0 + 1e-7 {
                break;
            }
            let mut y = 0.0f32;
            for seg in &sky[s..] {
                if seg.0 >= x + w - 1e-9 {
                    break;
                }
                y = y.max(seg.1);
            }
            if best.is_none_or(|b| y < b.0 - 1e-9) {
                best = Some((y, x, s));
            }
        }
        let Some((y, x, _)) = best else { return (corners, f32::INFINITY) };
        corners[i] = Vec2::new(x + pad, y + pad);
        top = top.max(y + h);
        // New skyline: segments left of x, the box top, what remains right of x + w.
        let mut next = Vec::with_capacity(sky.len() + 2);
        for &(sx, sy, sw) in &sky {
            let end = sx + sw;
            if end <= x + 1e-9 || sx >= x + w - 1e-9 {
                if sx >= x + w - 1e-9 && next.last().is_none_or(|l: &(f32, f32, f32)| l.0 + l.2 < x + w - 1e-9) {
                    next.push((x, y + h, w));
                }
                next.push((sx, sy, sw));
                continue;
            }
            if sx < x {
                next.push((sx, sy, x - sx));
            }
            if next.last().is_none_or(|l: &(f32, f32, f32)| l.0 + l.2 < x + w - 1e-9) {
                next.push((x, y + h, w));
            }
            if end > x + w {
                next.push((x + w, sy, end - x - w));
            }
        }
        if next.last().is_none_or(|l| l.0 + l.2 < x + w - 1e-9) {
            next.push((x, y + h, w));
        }
        // Merge neighbours of equal height.
        let mut merged: Vec<(f32, f32, f32)> = Vec::with_capacity(next.len());
        for seg in next {
            match merged.last_mut() {
                Some(l) if (l.1 - seg.1).abs() < 1e-9 => l.2 = seg.0 + seg.2 - l.0,
                _ => merged.push(seg),
            }
        }
        sky = merged;
    }
    (corners, top)
}
