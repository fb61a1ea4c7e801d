//! Object points: back-projection of masked depth and farthest point sampling.

use crate::geometry::Intrinsics;
use nalgebra::Point3;

/// Farthest point sampling: fills `out` with the indices of `out.len()` points of `points`,
/// starting at index 0 and adding, one at a time, the point farthest from those chosen so far
/// (ties: the lowest index), as the reference's CUDA kernel does. With fewer points than
/// `out.len()`, every index once, then repeats from the start. With no points, `out` is left
/// as it is.
///
/// `dist2` is caller-owned scratch of at least `points.len()`. Allocation-free; O(n·k).
pub fn farthest_point_sampling(points: &[Point3<f32>], dist2: &mut [f32], out: &mut [usize]) {
    let (n, k) = (points.len(), out.len());
    if n == 0 || k == 0 {
        return;
    }
    if n <= k {
        for (i, o) in out.iter_mut().enumerate() {
            *o = i % n;
        }
        return;
    }
    let dist2 = &mut dist2[..n];
    dist2.fill(f32::INFINITY);
    let mut last = 0usize;
    out[0] = 0;
    for slot in &mut out[1..] {
        let p = points[last];
        let mut best = (0usize, -1.0f32);
        for (i, d) in dist2.iter_mut().enumerate() {
            let e = (points[i] - p).norm_squared();
            if e < *d {
                *d = e;
            }
            if *d > best.1 {
                best = (i, *d);
            }
        }
        last = best.0;
        *slot = last;
    }
}

/// Back-project the pixels where `mask` holds and the depth is valid into camera-frame points
/// (metres), written from the start of `out`; returns how many were written. Pixel `(u, v)`
/// maps to `((u − cx)z/fx, (v − cy)z/fy, z)`. Points past `out.len()` are not written (a buffer
/// of one point per pixel always suffices).
pub fn backproject_masked(
    k: &Intrinsics,
    depth_mm: &[u16],
    mask: impl Fn(usize) -> bool,
    out: &mut [Point3<f32>],
) -> usize {
    let w = k.width as usize;
    let mut n = 0;
    for (i, &d) in depth_mm.iter().enumerate() {
        if n == out.len() {
            break;
        }
        if d == 0 || !mask(i) {
            continue;
        }
        let (u, v) = ((i % w) as f32, (i / w) as f32);
        out[n] = k.backproject(u, v, d as f32 * 1e-3);
        n += 1;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fps_starts_at_zero_and_spreads_out() {
        // Points on a line 0..10; FPS from 0 picks 10 next, then 5.
        let pts: Vec<_> = (0..=10).map(|i| Point3::new(i as f32, 0.0, 0.0)).collect();
        let mut scratch = vec![0.0; pts.len()];
        let mut idx = [0; 3];
        farthest_point_sampling(&pts, &mut scratch, &mut idx);
        assert_eq!(idx, [0, 10, 5]);
        let mut idx = [9; 5];
        farthest_point_sampling(&pts[..2], &mut scratch, &mut idx);
        assert_eq!(idx, [0, 1, 0, 1, 0]);
    }

    #[test]
    fn backprojection_inverts_projection() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 1.5,
            cy: 1.0,
            width: 4,
            height: 3,
        };
        let depth = vec![1000u16; 12];
        let mut out = [Point3::origin(); 12];
        assert_eq!(backproject_masked(&k, &depth, |i| i == 7, &mut out), 1);
        let uv = k.project(&out[0]).unwrap();
        let mut short = [Point3::origin(); 2];
        assert_eq!(backproject_masked(&k, &depth, |_| true, &mut short), 2);
        assert!((uv.x - 3.0).abs() < 1e-4 && (uv.y - 1.0).abs() < 1e-4);
    }
}
