//! What a whole steady-state frame allocates, on every thread, in calls and bytes: a recorded
//! can scene through the deployed loop (replay source on the capture thread → frame exchange →
//! the tracker with the shipped configuration: 100 particles, both encoder threads, keyframe
//! refinement on the shipped schedule → the JSONL and TUM sinks). A global allocator counts every
//! allocation of every thread (the capture thread, the tracker thread, the encoder's second
//! thread, the refinement) while armed from the 20th frame to the 40th.
//!
//! The frames are not allocation-free, and this test says by how much. Measured (`cargo test
//! --test frame_alloc -- --nocapture`, the smoke suite's can scene): an ordinary frame makes
//! 2,612 allocations of 55.9 MB in all (from 2,564 / 53.7 MB to 2,660 / 58.2 MB), a keyframe
//! 3,462 to 3,510 of 58.5 to 60.8 MB (two runs). Almost all of the bytes are tract's: it
//! allocates every intermediate tensor of every run of the encoder (100 particles in batches,
//! each batch's activations several MB) and frees it after; the PNG decoder, the refinement's
//! point sets and Jacobians and the sinks' lines are the rest. What the test holds is that the
//! cost is fixed: every frame of one kind allocates within 10 % of its kind's median, so nothing
//! grows with the stream's length, and the medians stay under bounds about 15 % over the
//! measurement. Running tract's plans on preallocated tensors is what would bring it to zero.

use icaps::Category;
use icaps::app::track::{self, TrackOptions};
use icaps::dataset::Dataset;
use icaps::frame::DepthFrame;
use icaps::pipeline::{self, DropPolicy, PipelineConfig};
use icaps::report::{FrameProcessor, PoseReport};
use icaps::sink::{JsonlSink, PoseSink, TumSink};
use icaps::source::Pacing;
use icaps::source::replay::ReplaySource;
use icaps::tracker::processor::{Mode, StreamTracker};
use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static ARMED: AtomicBool = AtomicBool::new(false);
static CALLS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

/// Counts every allocation of every thread while [`ARMED`].
struct CountingAll;

fn note(bytes: usize) {
    if ARMED.load(Ordering::Relaxed) {
        CALLS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(bytes as u64, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator, which upholds the
// GlobalAlloc contract; the counters are atomics, which never allocate.
unsafe impl GlobalAlloc for CountingAll {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same layout contract as our caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same layout contract as our caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: `ptr` came from this allocator (i.e. System) with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator (i.e. System) with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAll = CountingAll;

const FIRST: u64 = 20;
const LAST: u64 = 40;

/// The tracker, with the counters read at the start of every frame in the window: the
/// difference between two frames is everything every thread allocated in between.
struct Measured {
    inner: StreamTracker,
    /// `(frame index, calls, bytes)` at the start of each frame.
    marks: Vec<(u64, u64, u64)>,
    /// What each frame of the window was (from its report).
    kinds: Vec<Kind>,
}

/// Frames differ in their work: a keyframe refines, a start initialises from the detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Frame,
    Keyframe,
    Start,
}

impl FrameProcessor for Measured {
    fn process(&mut self, frame: &DepthFrame, report: &mut PoseReport) {
        if (FIRST..=LAST).contains(&frame.index) {
            ARMED.store(false, Ordering::SeqCst);
            self.marks.push((
                frame.index,
                CALLS.load(Ordering::SeqCst),
                BYTES.load(Ordering::SeqCst),
            ));
            ARMED.store(frame.index < LAST, Ordering::SeqCst);
        }
        self.inner.process(frame, report);
        if (FIRST..LAST).contains(&frame.index) {
            let o = report.objects.first();
            self.kinds.push(match o {
                Some(o) if o.initialised => Kind::Start,
                Some(o) if o.refined || o.keyframe.is_some() => Kind::Keyframe,
                _ => Kind::Frame,
            });
        }
    }
}

fn median(v: &mut [u64]) -> u64 {
    v.sort_unstable();
    v[v.len() / 2]
}

#[test]
fn a_steady_state_frame_allocates_the_same_every_time_on_every_thread() {
    let dir = std::env::temp_dir().join(format!("icaps-frame-alloc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let info = icaps::app::synth::run(
        &icaps::app::synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(48),
            show_progress: false,
            meshes: None,
        },
        &data,
    )
    .expect("synth smoke");
    let scene = info
        .scenes
        .iter()
        .find(|s| {
            s.objects
                .iter()
                .any(|o| o.target && o.category == Category::Can)
        })
        .expect("a can scene")
        .clone();
    let mut opts = TrackOptions::new();
    opts.cache = dir.join("cache");
    opts.show_progress = false;
    opts.categories = Some(vec![Category::Can]);
    let config = opts.load_config().unwrap();
    let ds = Dataset::open(&data).unwrap();
    let k = ds.info().intrinsics;
    let targets = track::targets(&scene, &opts);
    let mut kits = HashMap::new();
    let tracks = track::scene_tracks(&targets, k, &config, &opts, &mut kits).unwrap();
    let mut processor = Measured {
        inner: StreamTracker::new(tracks, Mode::Track).unwrap(),
        marks: Vec::with_capacity(64),
        kinds: Vec::with_capacity(64),
    };
    let mut source = ReplaySource::new(ds, &scene.name, Pacing::AsFastAsPossible).unwrap();
    let mut jsonl = JsonlSink::create(dir.join("p.jsonl"), &scene.name).unwrap();
    let mut tum = TumSink::new(&dir, &scene.name).unwrap();
    let mut sinks: [&mut dyn PoseSink; 2] = [&mut jsonl, &mut tum];
    let pipeline_config = PipelineConfig {
        drop_policy: DropPolicy::Block,
        frame_budget_ms: 0.0,
        ..config.pipeline
    };
    let summary = pipeline::run(&mut source, &mut processor, &mut sinks, &pipeline_config).unwrap();
    ARMED.store(false, Ordering::SeqCst);
    assert_eq!(summary.frames_processed, 48);

    // Per frame: what was allocated from its start to the next frame's.
    let marks = &processor.marks;
    assert_eq!(marks.len() as u64, LAST - FIRST + 1);
    let mut keyframes = (Vec::new(), Vec::new());
    let mut others = (Vec::new(), Vec::new());
    for (w, &kind) in marks.windows(2).zip(&processor.kinds) {
        let (index, calls, bytes) = (w[0].0, w[1].1 - w[0].1, w[1].2 - w[0].2);
        eprintln!(
            "frame {index} ({kind:?}): {calls} allocations, {:.2} MB",
            bytes as f64 / 1e6
        );
        let into = match kind {
            Kind::Frame => &mut others,
            Kind::Keyframe => &mut keyframes,
            // A restart (the track lost its object) costs an initialisation: not steady state.
            Kind::Start => continue,
        };
        into.0.push(calls);
        into.1.push(bytes);
    }
    assert!(
        others.0.len() >= 15 && !keyframes.0.is_empty(),
        "{:?}",
        processor.kinds
    );
    let (key_calls, key_bytes) = (median(&mut keyframes.0), median(&mut keyframes.1));
    let (calls, bytes) = (median(&mut others.0), median(&mut others.1));
    eprintln!(
        "median frame: {calls} allocations, {:.2} MB; keyframe: {key_calls} allocations, {:.2} MB",
        bytes as f64 / 1e6,
        key_bytes as f64 / 1e6
    );
    // A fixed cost: every frame of a kind within 10 % (and 50 calls) of its kind's median.
    for (kind, (c, b), (mc, mb)) in [
        ("frame", &others, (calls, bytes)),
        ("keyframe", &keyframes, (key_calls, key_bytes)),
    ] {
        for (&ci, &bi) in c.iter().zip(b) {
            assert!(
                ci.abs_diff(mc) <= 50 + mc / 10,
                "{kind}: {ci} calls, median {mc}"
            );
            assert!(
                bi.abs_diff(mb) <= mb / 10 + 4096,
                "{kind}: {bi} bytes, median {mb}"
            );
        }
    }
    // The bounds, 15 % over what was measured (see the module's documentation).
    assert!(
        calls <= 3_000 && bytes <= 64_000_000,
        "{calls} calls, {bytes} bytes a frame"
    );
    assert!(
        key_calls <= 4_000 && key_bytes <= 70_000_000,
        "{key_calls} calls, {key_bytes} bytes a keyframe"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
