//! The observation of a set of hypotheses (paper §III-B, eq. 3): crop each hypothesis's RoI
//! from the depth image, normalise it by the hypothesis, encode all crops, and score each code
//! against the codebook by cosine similarity.

use crate::codebook::{Codebook, normalise};
use crate::filter::Hypothesis;
use crate::filter::crop::{DepthView, crop_normalised};
use crate::geometry::Intrinsics;
use crate::geometry::roi::Roi;
use crate::nn::{CropEncoder, ModelError};
use crate::report::StageTimings;

/// Buffers and encoders for up to `max_rows` crops a frame.
#[derive(Debug)]
pub struct Observer {
    encoders: Box<[Box<dyn CropEncoder>]>,
    crop_px: usize,
    side_per_size: f32,
    /// `max_rows` crops and codes, sized once in `new`.
    crops: Box<[f32]>,
    codes: Box<[f32]>,
    /// Times of the last call (crop, encode and similarity; the rest 0).
    pub times: StageTimings,
}

impl Observer {
    /// An observer with `encoders` (one per thread that encodes; one is enough) for up to
    /// `max_rows` hypotheses a call.
    pub fn new(
        encoders: Vec<Box<dyn CropEncoder>>,
        side_per_size: f32,
        max_rows: usize,
    ) -> Observer {
        let (crop_len, code_dim) = encoders
            .first()
            .map_or((0, 0), |e| (e.crop_len(), e.code_dim()));
        Observer {
            crop_px: (crop_len as f64).sqrt().round() as usize,
            side_per_size,
            crops: vec![0.0; max_rows * crop_len].into_boxed_slice(),
            codes: vec![0.0; max_rows * code_dim].into_boxed_slice(),
            times: StageTimings::default(),
            encoders: encoders.into_boxed_slice(),
        }
    }

    /// The crop of row `i` from the last call (for pictures and tests).
    pub fn crop(&self, i: usize) -> &[f32] {
        let n = self.crop_px * self.crop_px;
        &self.crops[i * n..(i + 1) * n]
    }

    /// The normalised code of row `i` from the last call.
    pub fn code(&self, i: usize) -> &[f32] {
        let d = self.code_dim();
        &self.codes[i * d..(i + 1) * d]
    }

    pub fn code_dim(&self) -> usize {
        self.encoders.first().map_or(0, |e| e.code_dim())
    }

    /// Crop, encode and score `hyps` into `similarity` (`hyps.len() × codebook.len()`).
    /// A hypothesis without a valid window (behind the camera) gets an all-zero crop.
    ///
    /// Allocation-free on our side (tract allocates inside); with two encoders the crops are
    /// split over two threads of rayon's pool. Called once per frame on the tracker thread.
    ///
    /// # Errors
    /// The encoder fails.
    pub fn observe(
        &mut self,
        depth: DepthView<'_>,
        k: &Intrinsics,
        hyps: &[Hypothesis],
        codebook: &Codebook,
        similarity: &mut [f32],
    ) -> Result<(), ModelError> {
        let t0 = std::time::Instant::now();
        let n = hyps.len();
        let px = self.crop_px;
        let len = px * px;
        for (h, crop) in hyps.iter().zip(self.crops.chunks_mut(len)) {
            match Roi::of_hypothesis(k, h.u, h.v, h.z, h.s, self.side_per_size) {
                Some(roi) => crop_normalised(depth, &roi, h.z, h.s, px, crop),
                None => crop.fill(0.0),
            }
        }
        let t1 = std::time::Instant::now();
        let d = self.code_dim();
        let crops = &self.crops[..n * len];
        let codes = &mut self.codes[..n * d];
        match &mut self.encoders[..] {
            [a, b, ..] if n >= 2 * a.chunk() => {
                // Split on a chunk boundary so neither half pads more than the whole would.
                let half = n.div_ceil(2).div_ceil(a.chunk()) * a.chunk();
                let (ca, cb) = crops.split_at(half * len);
                let (oa, ob) = codes.split_at_mut(half * d);
                let (ra, rb) = rayon::join(|| a.encode(ca, oa), || b.encode(cb, ob));
                ra?;
                rb?;
            }
            [a, ..] => a.encode(crops, codes)?,
            [] => {}
        }
        for c in codes.chunks_mut(d.max(1)) {
            normalise(c);
        }
        let t2 = std::time::Instant::now();
        codebook.similarity(codes, n, similarity);
        let ms = |a: std::time::Instant, b: std::time::Instant| (b - a).as_secs_f32() * 1e3;
        let t3 = std::time::Instant::now();
        self.times = StageTimings {
            crop_ms: ms(t0, t1),
            encode_ms: ms(t1, t2),
            similarity_ms: ms(t2, t3),
            ..StageTimings::default()
        };
        Ok(())
    }
}
