//! The codebook: the canonical instance rendered at every rotation of the grid and encoded
//! (paper §III-B), the similarity kernel that scores particle embeddings against
//! it, and its versioned file.
//!
//! Codes are L2-normalised once, so cosine similarity is a dot product: a batch of `n`
//! normalised embeddings against `m` codes is one `n × d · d × m` matrix product
//! ([`Codebook::similarity`], via `matrixmultiply`'s SIMD kernels; `benches/codebook.rs`
//! compares it with the naive loop).
//!
//! File (`<cache>/<category>.codebook`): the magic `ICAPSCB\0`, a little-endian `u32` format
//! version, a `u32` header length and a JSON [`CodebookHeader`] (category, the SHA-256 of the
//! encoder that made it, the grid spec, code size and crop geometry), then per rotation a `f32`
//! scale and `code_dim` `i8` values (`code ≈ scale · q / 127`), and last the SHA-256 of those
//! rows (a corrupt file is refused, and rebuilt). The grid itself is rebuilt from
//! its spec (deterministic). A header whose encoder hash or grid differs from what the tracker
//! runs is stale: the tracker rebuilds it.

use crate::Category;
use crate::geometry::rotation_grid::{GridSpec, RotationGrid};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"ICAPSCB\0";
/// The codebook file format this code reads and writes.
pub const FORMAT_VERSION: u32 = 2;

/// Bytes of the SHA-256 of the codes that ends a codebook file (format 2).
const DIGEST_LEN: usize = 32;

/// Version of how [`build`] renders and normalises the views. The cache names it beside the
/// encoder's hash and the grid, so a codebook built by an older renderer is never reused (the
/// file format may be unchanged while the codes are not). Bump it with any change to the views.
pub const RENDER_VERSION: u32 = 2;

/// What a codebook was built from; a cached file is reused only if all of it matches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CodebookHeader {
    pub category: Category,
    /// SHA-256 of the encoder ONNX file that encoded the renders.
    pub encoder_sha256: String,
    pub grid: GridSpec,
    pub count: usize,
    pub code_dim: usize,
    pub crop_px: usize,
    /// Render distance of the canonical instance, in object sizes.
    pub z0: f32,
    /// Metric crop side per unit of object size.
    pub side_per_size: f32,
}

/// The longest header (JSON) a codebook file may have.
const MAX_HEADER_BYTES: u64 = 64 << 10;

/// Problems with a codebook file.
#[derive(Debug, thiserror::Error)]
pub enum CodebookError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a codebook file ({message})")]
    Format { path: PathBuf, message: String },
    /// The file is fine but was built for another encoder, grid or crop (rebuild it).
    #[error("{path}: stale codebook: {message}")]
    Stale { path: PathBuf, message: String },
    /// The encoder's crop or code size is not the header's.
    #[error("codebook: {0}")]
    Mismatch(String),
    /// The encoder failed while encoding the views.
    #[error(transparent)]
    Encoder(#[from] crate::nn::ModelError),
    /// Codes of the wrong length were given to `from_codes`.
    #[error("{count} rotations need {expected} code values, got {got}")]
    Size {
        count: usize,
        expected: usize,
        got: usize,
    },
}

/// Encoded views of the canonical instance on a rotation grid.
#[derive(Debug, Clone)]
pub struct Codebook {
    pub header: CodebookHeader,
    grid: RotationGrid,
    /// `count × code_dim`, each row L2-normalised.
    codes: Vec<f32>,
}

/// Scale `v` to unit length in place (a zero vector stays zero). Allocation-free.
pub fn normalise(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 1e-12 {
        let inv = 1.0 / n;
        v.iter_mut().for_each(|x| *x *= inv);
    }
}

impl Codebook {
    /// A codebook from raw codes (`grid.len() × header.code_dim`, any scale).
    ///
    /// # Errors
    /// The code count does not match the grid.
    pub fn from_codes(
        header: CodebookHeader,
        grid: RotationGrid,
        mut codes: Vec<f32>,
    ) -> Result<Codebook, CodebookError> {
        let expected = grid.len() * header.code_dim;
        if codes.len() != expected || header.count != grid.len() {
            return Err(CodebookError::Size {
                count: grid.len(),
                expected,
                got: codes.len(),
            });
        }
        for row in codes.chunks_mut(header.code_dim.max(1)) {
            normalise(row);
        }
        Ok(Codebook {
            header,
            grid,
            codes,
        })
    }

    pub fn grid(&self) -> &RotationGrid {
        &self.grid
    }

    pub fn len(&self) -> usize {
        self.header.count
    }

    pub fn is_empty(&self) -> bool {
        self.header.count == 0
    }

    pub fn code_dim(&self) -> usize {
        self.header.code_dim
    }

    /// The normalised code of rotation `i`.
    pub fn code(&self, i: usize) -> &[f32] {
        let d = self.header.code_dim;
        &self.codes[i * d..(i + 1) * d]
    }

    /// Cosine similarities of `n` L2-normalised embeddings (`n × code_dim`, row-major) with
    /// every code, into `out` (`n × len()`, row-major).
    ///
    /// Allocation-free; called once per frame on the tracker thread.
    ///
    /// # Panics
    /// If `embeddings` or `out` are shorter than `n` rows (a caller bug).
    pub fn similarity(&self, embeddings: &[f32], n: usize, out: &mut [f32]) {
        let (d, m) = (self.header.code_dim, self.header.count);
        assert!(embeddings.len() >= n * d && out.len() >= n * m);
        if n == 0 || m == 0 {
            return;
        }
        // SAFETY: sgemm reads `a` as n×d (row stride d), `b` as d×m from the codes stored
        // m×d (so row stride 1, column stride d), writes `c` as n×m (row stride m); the asserts
        // above guarantee every index it touches is inside the slices, which do not overlap.
        unsafe {
            matrixmultiply::sgemm(
                n,
                d,
                m,
                1.0,
                embeddings.as_ptr(),
                d as isize,
                1,
                self.codes.as_ptr(),
                1,
                d as isize,
                0.0,
                out.as_mut_ptr(),
                m as isize,
                1,
            );
        }
    }

    /// The same as [`Codebook::similarity`] with a plain loop (the benchmark's baseline and
    /// the test oracle).
    pub fn similarity_naive(&self, embeddings: &[f32], n: usize, out: &mut [f32]) {
        let (d, m) = (self.header.code_dim, self.header.count);
        for i in 0..n {
            let e = &embeddings[i * d..(i + 1) * d];
            for r in 0..m {
                let c = &self.codes[r * d..(r + 1) * d];
                out[i * m + r] = e.iter().zip(c).map(|(a, b)| a * b).sum();
            }
        }
    }

    /// Write the codebook to `path` (int8 codes with a scale per row).
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn save(&self, path: &Path) -> Result<(), CodebookError> {
        let io = |source| CodebookError::Io {
            path: path.to_path_buf(),
            source,
        };
        let header = serde_json::to_vec(&self.header).map_err(|e| CodebookError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let d = self.header.code_dim;
        let mut bytes = Vec::with_capacity(16 + header.len() + self.len() * (4 + d));
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&(header.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&header);
        for row in self.codes.chunks(d.max(1)) {
            let max = row.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let scale = if max > 0.0 { max } else { 1.0 };
            bytes.extend_from_slice(&scale.to_le_bytes());
            bytes.extend(
                row.iter()
                    .map(|v| ((v / scale * 127.0).round().clamp(-127.0, 127.0) as i8) as u8),
            );
        }
        // The body's SHA-256 closes the file: a flipped byte is found, not tracked with.
        let body_start = 16 + header.len();
        let digest = Sha256::digest(&bytes[body_start..]);
        bytes.extend_from_slice(&digest);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        // Write to a temporary name and rename, so a crash never leaves a half codebook.
        let tmp = path.with_extension("codebook.partial");
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&bytes).map_err(io)?;
        f.sync_all().map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Read a codebook and check it against what the caller runs (`expected`: category,
    /// encoder hash, grid, code size and crop geometry; the count is checked against the grid).
    ///
    /// # Errors
    /// A missing, truncated or foreign file ([`CodebookError::Format`]/`Io`), or one built for
    /// something else ([`CodebookError::Stale`], which the tracker answers by rebuilding).
    pub fn load(path: &Path, expected: &CodebookHeader) -> Result<Codebook, CodebookError> {
        let io = |source| CodebookError::Io {
            path: path.to_path_buf(),
            source,
        };
        // No more than a codebook of the expected grid can be (at most every spiral sample kept):
        // a larger file is refused unread.
        let rotations = expected.grid.full_count as u64;
        let most = (16 + MAX_HEADER_BYTES + DIGEST_LEN as u64)
            .saturating_add(rotations.saturating_mul(4 + expected.code_dim as u64));
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        if len > most {
            return Err(CodebookError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "{len} bytes; a codebook of at most {rotations} rotations is at most {most}"
                ),
            });
        }
        let mut bytes = Vec::with_capacity(len as usize);
        std::io::Read::read_to_end(&mut std::io::Read::take(file, most + 1), &mut bytes)
            .map_err(io)?;
        let format = |message: String| CodebookError::Format {
            path: path.to_path_buf(),
            message,
        };
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err(format("bad magic".into()));
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if version != FORMAT_VERSION {
            return Err(CodebookError::Stale {
                path: path.to_path_buf(),
                message: format!("format version {version}, this build reads {FORMAT_VERSION}"),
            });
        }
        let hlen = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
        let header_bytes = bytes
            .get(16..16 + hlen)
            .ok_or_else(|| format("truncated header".into()))?;
        let header: CodebookHeader =
            serde_json::from_slice(header_bytes).map_err(|e| format(format!("header: {e}")))?;
        let mut want = expected.clone();
        want.count = header.count;
        if header != want {
            return Err(CodebookError::Stale {
                path: path.to_path_buf(),
                message: format!("built for {header:?}, the tracker runs {want:?}"),
            });
        }
        let d = header.code_dim;
        let rest = &bytes[16 + hlen..];
        let need = header.count.saturating_mul(4 + d);
        if rest.len() != need.saturating_add(DIGEST_LEN) {
            return Err(format(format!(
                "{} rotations of {d} codes need {need} bytes and a {DIGEST_LEN}-byte checksum, \
                 the file has {}",
                header.count,
                rest.len()
            )));
        }
        let (body, digest) = rest.split_at(need);
        if Sha256::digest(body).as_slice() != digest {
            return Err(format(
                "the codes do not match their checksum (the file is corrupt)".into(),
            ));
        }
        let grid = RotationGrid::new(header.grid);
        if grid.len() != header.count {
            return Err(CodebookError::Stale {
                path: path.to_path_buf(),
                message: format!(
                    "the grid now has {} rotations, the file {}",
                    grid.len(),
                    header.count
                ),
            });
        }
        let mut codes = Vec::with_capacity(header.count * d);
        for row in body.chunks_exact(4 + d) {
            let scale = f32::from_le_bytes([row[0], row[1], row[2], row[3]]);
            codes.extend(row[4..].iter().map(|&b| (b as i8) as f32 * scale / 127.0));
        }
        Codebook::from_codes(header, grid, codes)
    }
}

/// Render the canonical instance at every rotation of `grid` and encode the views: the
/// codebook of paper §III-B. Each view is the crop a perfect observation of a unit-size object
/// at `z0` would give (object on the optical axis, so the rotation is allocentric), normalised
/// as the tracker's crops are, with empty pixels as far background (1). `progress` is told how
/// many views are done after each encoder chunk.
///
/// # Errors
/// The encoder fails, or the header disagrees with the encoder's crop or code size.
pub fn build(
    header: CodebookHeader,
    grid: RotationGrid,
    canonical: &crate::mesh::Mesh,
    encoder: &mut crate::nn::Encoder,
    mut progress: impl FnMut(usize),
) -> Result<Codebook, CodebookError> {
    use crate::geometry::{Intrinsics, ObjectPose};
    use crate::mesh::render::{DepthBuffer, Rasterizer};
    let px = header.crop_px;
    if encoder.crop_len() != px * px || encoder.code_dim() != header.code_dim {
        return Err(CodebookError::Mismatch(format!(
            "the encoder takes {} values and gives {} codes, the header says {px}² and {}",
            encoder.crop_len(),
            encoder.code_dim(),
            header.code_dim
        )));
    }
    let f = px as f32 * header.z0 / header.side_per_size;
    let c = (px as f32 - 1.0) / 2.0;
    let k = Intrinsics {
        fx: f,
        fy: f,
        cx: c,
        cy: c,
        width: px as u32,
        height: px as u32,
    };
    // Built once per codebook; every view draws the coarsest level within a quarter pixel of
    // the full mesh (the views share z0 and the crop, so in practice one level).
    let lod = crate::mesh::LodMesh::new(canonical);
    let mut raster = Rasterizer::new();
    // A closed canonical mesh is seen from outside (at z0, far beyond the near plane): culling
    // back faces skips half the triangles and changes no pixel beyond rounding at the
    // silhouette (`mesh::render` tests `back_face_culling_changes_nothing_for_closed_meshes`).
    raster.set_back_face_culling(canonical.check_closed().is_ok());
    let mut buf = DepthBuffer::new(px as u32, px as u32);
    let chunk = encoder.chunk();
    let mut crops = vec![0.0f32; chunk * px * px];
    let mut codes = vec![0.0f32; grid.len() * header.code_dim];
    for (start, out) in (0..grid.len())
        .step_by(chunk)
        .zip(codes.chunks_mut(chunk * header.code_dim))
    {
        let views = out.len() / header.code_dim;
        for (j, crop) in crops.chunks_mut(px * px).take(views).enumerate() {
            buf.clear();
            let pose = ObjectPose::new(
                grid.rotations()[start + j],
                nalgebra::Vector3::new(0.0, 0.0, header.z0),
                1.0,
            );
            raster.draw(&mut buf, &k, lod.select(&k, &pose), &pose, 1);
            for (o, &d) in crop.iter_mut().zip(&buf.depth_m) {
                *o = if d > 0.0 {
                    (d - header.z0 + 0.5).clamp(0.0, 1.0)
                } else {
                    1.0
                };
            }
        }
        encoder.encode(&crops[..views * px * px], out)?;
        progress(start + views);
    }
    Codebook::from_codes(header, grid, codes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_book(seed: u64, d: usize) -> Codebook {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut rng = Rng::new(seed);
        let codes: Vec<f32> = (0..grid.len() * d).map(|_| rng.normal(0.0, 1.0)).collect();
        let header = CodebookHeader {
            category: Category::Mug,
            encoder_sha256: "abc".into(),
            grid: grid.spec,
            count: grid.len(),
            code_dim: d,
            crop_px: 64,
            z0: 3.5,
            side_per_size: 0.896,
        };
        Codebook::from_codes(header, grid, codes).unwrap()
    }

    #[test]
    fn the_fast_kernel_matches_the_naive_loop() {
        let book = random_book(1, 128);
        let mut rng = Rng::new(2);
        let n = 7;
        let mut e: Vec<f32> = (0..n * 128).map(|_| rng.normal(0.0, 1.0)).collect();
        e.chunks_mut(128).for_each(normalise);
        let mut fast = vec![0.0; n * book.len()];
        let mut slow = vec![0.0; n * book.len()];
        book.similarity(&e, n, &mut fast);
        book.similarity_naive(&e, n, &mut slow);
        let worst = fast
            .iter()
            .zip(&slow)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-5, "{worst}");
        // A code matched with itself scores 1.
        let mut own = vec![0.0; book.len()];
        book.similarity(book.code(5), 1, &mut own);
        assert!((own[5] - 1.0).abs() < 1e-5);
        assert!(own.iter().all(|&s| s <= 1.0 + 1e-5));
    }

    #[test]
    fn save_and_load_round_trip_and_stale_files_are_refused() {
        let book = random_book(3, 16);
        let path = std::env::temp_dir().join(format!("icaps_cb_{}.codebook", std::process::id()));
        book.save(&path).unwrap();
        let back = Codebook::load(&path, &book.header).unwrap();
        assert_eq!(back.len(), book.len());
        // int8 codes: cosine with the original stays close to 1.
        for i in [0, 10, book.len() - 1] {
            let c: f32 = back
                .code(i)
                .iter()
                .zip(book.code(i))
                .map(|(a, b)| a * b)
                .sum();
            assert!(c > 0.999, "{c}");
        }
        let mut other = book.header.clone();
        other.encoder_sha256 = "def".into();
        assert!(matches!(
            Codebook::load(&path, &other),
            Err(CodebookError::Stale { .. })
        ));
        let bytes = std::fs::read(&path).unwrap();
        // One flipped bit in the middle of the codes.
        let mut flipped = bytes.clone();
        let middle = flipped.len() / 2;
        flipped[middle] ^= 0x10;
        std::fs::write(&path, &flipped).unwrap();
        let err = Codebook::load(&path, &book.header).unwrap_err();
        assert!(err.to_string().contains("checksum"), "{err}");
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let err = Codebook::load(&path, &book.header).unwrap_err();
        assert!(err.to_string().contains("bytes"), "{err}");
        std::fs::write(&path, b"not a codebook at all").unwrap();
        assert!(matches!(
            Codebook::load(&path, &book.header),
            Err(CodebookError::Format { .. })
        ));
        // A (sparse) file far larger than any codebook of the grid is refused unread.
        std::fs::File::create(&path)
            .unwrap()
            .set_len(1 << 34)
            .unwrap();
        let err = Codebook::load(&path, &book.header).unwrap_err().to_string();
        assert!(
            err.contains("17179869184 bytes; a codebook of at most"),
            "{err}"
        );
        std::fs::remove_file(&path).ok();
    }
}
