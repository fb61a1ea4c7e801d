"""Training of the three iCaps networks for one object category.

Modules, in the order the data flows through them:

* ``data``        reads (and validates) the dataset that ``icaps datagen`` writes.
* ``fake_data``   writes a small dataset in exactly that format from analytic shapes.
* ``augment``     on-the-fly augmentation of the auto-encoder inputs.
* ``ae``          depth auto-encoder (the encoder is what the tracker runs).
* ``deepsdf``     DeepSDF auto-decoder, latent reconstruction, surface extraction.
* ``sdf_weights`` raw SDF-decoder weights for the Rust side, plus a numpy reference evaluator.
* ``latentnet``   point network regressing the DeepSDF latent from a partial cloud.
* ``geometry``    quaternions, farthest point sampling, Chamfer distance.
* ``macs``        multiply-accumulate counts of a model.
* ``loop``        shared training-loop pieces: schedules, loss history, checkpoints.
* ``export``      ONNX export, onnxruntime checks and timing, int8 (QOp-std) quantisation.
* ``manifest``    ``models/<category>/manifest.toml`` and file hashes.

Conventions (those of the Rust side, README.md "Dataset layout"): object frame NOCS canonical
(box centred at the origin, y up, box diagonal 1), quaternions ``(w, x, y, z)``; lengths in the
object frame are "canonical units" (fractions of the box diagonal).
"""
