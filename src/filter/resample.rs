//! Systematic resampling (one uniform draw, `n` evenly spaced pointers into the cumulative
//! weights), as the iCaps code does every frame.

/// Fill `parents` with the indices systematic resampling picks from `weights` (any positive
/// scale) with the single offset `u0 ∈ [0, 1)`. Falls back to the identity when the weights sum
/// to zero or are not finite. Allocation-free; called once per frame.
pub fn systematic(weights: &[f32], u0: f32, parents: &mut [u32]) {
    let n = parents.len();
    let total: f64 = weights.iter().map(|&w| w as f64).sum();
    if n == 0 || weights.is_empty() || !(total > 0.0 && total.is_finite()) {
        for (i, p) in parents.iter_mut().enumerate() {
            *p = (i % weights.len().max(1)) as u32;
        }
        return;
    }
    let step = total / n as f64;
    let mut pointer = u0.clamp(0.0, 1.0) as f64 * step;
    let mut cumulative = weights[0] as f64;
    let mut j = 0usize;
    for p in parents.iter_mut() {
        while pointer > cumulative && j + 1 < weights.len() {
            j += 1;
            cumulative += weights[j] as f64;
        }
        *p = j as u32;
        pointer += step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_follow_the_weights() {
        let w = [0.1, 0.0, 0.6, 0.3];
        let mut p = [0u32; 10];
        systematic(&w, 0.5, &mut p);
        let count = |k| p.iter().filter(|&&x| x == k).count();
        assert_eq!((count(0), count(1), count(2), count(3)), (1, 0, 6, 3));
        assert!(p.windows(2).all(|w| w[0] <= w[1]), "sorted: {p:?}");
    }

    #[test]
    fn any_offset_gives_each_particle_floor_or_ceil_of_its_share() {
        let w = [0.25f32, 0.05, 0.45, 0.25];
        for k in 0..20 {
            let mut p = [0u32; 20];
            systematic(&w, (k as f32 + 0.5) / 20.0, &mut p);
            for (i, &wi) in w.iter().enumerate() {
                let c = p.iter().filter(|&&x| x == i as u32).count() as f32;
                let share = wi * 20.0;
                assert!(
                    c >= share.floor() - 1e-3 && c <= share.ceil() + 1e-3,
                    "{i}: {c}"
                );
            }
        }
    }

    #[test]
    fn degenerate_weights_keep_every_particle() {
        let mut p = [9u32; 4];
        systematic(&[0.0; 4], 0.3, &mut p);
        assert_eq!(p, [0, 1, 2, 3]);
        systematic(&[f32::NAN, 1.0, 1.0, 1.0], 0.3, &mut p);
        assert_eq!(p, [0, 1, 2, 3]);
    }
}
