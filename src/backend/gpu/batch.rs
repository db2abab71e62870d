//! A batch on the GPU: resident buffers per sub-batch, and the chunk loop.

use std::ops::Range;
use std::sync::Arc;

use super::contract::{Bound, Params};
use super::plan;
use super::shader::{real_bytes, ShaderVariant};
use super::Context;
use crate::backend::{check_advance_lengths, coef, Batch, BatchSpec, Precision, Shapes};
use crate::error::{Error, Result};

/// Largest workgroup the batch asks for (every WebGPU adapter allows 256).
const MAX_WORKGROUP: u32 = 256;

/// The resident buffers of one sub-batch of cases.
struct SubBatch {
    cases: Range<usize>,
    coef: wgpu::Buffer,
    state: wgpu::Buffer,
    /// Per-case shapes of these cases; `None` where the shapes are shared.
    phi_in: Option<wgpu::Buffer>,
    phi_out: Option<wgpu::Buffer>,
}

/// Chunk buffers shared by the sub-batches (they run one after another), grown on demand.
struct ChunkBuffers {
    inputs: wgpu::Buffer,
    outputs: wgpu::Buffer,
    readback: wgpu::Buffer,
}

pub(crate) struct GpuBatch {
    spec: BatchSpec,
    ctx: Arc<Context>,
    pipeline: Arc<wgpu::ComputePipeline>,
    subs: Vec<SubBatch>,
    max_cases: usize,
    max_binding: u64,
    /// Shared shapes, output kinds, `Params` and the shader's completed-steps word (`done`).
    shared: SharedBuffers,
    /// Most steps one dispatch may run (the driver's loop cap, where it has one).
    max_steps_per_dispatch: usize,
    chunk: Option<ChunkBuffers>,
    /// What [`Batch::notes`] returns.
    notes: Vec<String>,
}

/// `values` in the working precision, as bytes.
fn to_bytes(values: impl Iterator<Item = f64>, precision: Precision) -> Vec<u8> {
    match precision {
        Precision::F32 => values.flat_map(|v| (v as f32).to_le_bytes()).collect(),
        Precision::F64 => values.flat_map(f64::to_le_bytes).collect(),
    }
}

/// Bytes in the working precision back to f64.
fn from_bytes(bytes: &[u8], precision: Precision) -> Vec<f64> {
    match precision {
        Precision::F32 => bytes
            .chunks_exact(4)
            .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            .collect(),
        Precision::F64 => bytes
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("chunks_exact(8) yields 8 bytes")))
            .collect(),
    }
}

/// wgpu rejects zero-sized bindings and wants sizes in multiples of 4: round up to 8, at least 16.
fn binding_size(bytes: u64) -> u64 {
    bytes.max(16).div_ceil(8) * 8
}

/// Largest power of two not above `x` (x >= 1).
fn floor_pow2(x: u32) -> u32 {
    1 << (31 - x.max(1).leading_zeros())
}

/// The resident buffers every sub-batch shares.
struct SharedBuffers {
    phi_in: Option<wgpu::Buffer>,
    phi_out: Option<wgpu::Buffer>,
    quantity: wgpu::Buffer,
    params: wgpu::Buffer,
    done: wgpu::Buffer,
}

/// Creates buffers on one device and fills them (`COPY_DST` is added to every usage).
struct Uploader<'a> {
    ctx: &'a Context,
    precision: Precision,
}

impl Uploader<'_> {
    /// A buffer holding `bytes` (at least [`binding_size`] of them).
    fn bytes(&self, label: &str, bytes: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        let buffer = self.empty(label, binding_size(bytes.len() as u64), usage);
        self.ctx.queue.write_buffer(&buffer, 0, bytes);
        buffer
    }

    /// A storage buffer holding `values` in the working precision.
    fn reals(&self, label: &str, values: impl Iterator<Item = f64>) -> wgpu::Buffer {
        let bytes = to_bytes(values, self.precision);
        self.bytes(label, &bytes, wgpu::BufferUsages::STORAGE)
    }

    /// An uninitialised buffer of `size` bytes.
    fn empty(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }
}

impl GpuBatch {
    /// Plans, compiles and uploads a batch: the sub-batch split, the shader variant, the
    /// per-dispatch step limit, then the resident buffers (out-of-memory becomes `Error::Gpu`).
    pub(crate) fn new(
        ctx: Arc<Context>,
        spec: &BatchSpec,
        max_binding: u64,
        subgroups: bool,
        steps_per_dispatch: Option<usize>,
    ) -> Result<Self> {
        let precision = ctx.precision;
        let split = plan::plan_split(spec, precision, max_binding)?;
        let notes = memory_notes(&ctx, spec, &split);
        let variant = choose_variant(&ctx, spec, subgroups);
        let pipeline = ctx.pipeline(&variant)?;
        let max_steps_per_dispatch =
            steps_per_dispatch_limit(&ctx, spec, &variant, steps_per_dispatch);

        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let up = Uploader {
            ctx: &ctx,
            precision,
        };
        let coefs = spec.packed_coefficients();
        let subs = split
            .subs
            .into_iter()
            .map(|cases| upload_sub_batch(&up, spec, &coefs, cases))
            .collect();
        let shared = upload_shared(&up, spec);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!(
                "cannot allocate {:.1} MiB for the batch on {}: {e}",
                plan::resident_bytes(spec, precision) as f64 / 1048576.0,
                ctx.info.name
            )));
        }
        ctx.check()?;
        Ok(Self {
            spec: spec.clone(),
            max_cases: split.max_cases,
            ctx,
            pipeline,
            subs,
            max_binding,
            shared,
            max_steps_per_dispatch,
            chunk: None,
            notes,
        })
    }

    /// Chunk buffers able to hold `in_bytes` of inputs and `out_bytes` of outputs.
    fn ensure_chunk_buffers(&mut self, in_bytes: u64, out_bytes: u64) -> Result<()> {
        let fits = self
            .chunk
            .as_ref()
            .is_some_and(|c| c.inputs.size() >= in_bytes && c.outputs.size() >= out_bytes);
        if fits {
            return Ok(());
        }
        // Grow geometrically so that slowly growing chunks do not reallocate every call.
        // Never past the binding limit (a multiple of 8), which every piece fits by construction.
        let cap = self.max_binding;
        let grow = |old: Option<u64>, want: u64| {
            let grown = binding_size(want.max(old.map_or(0, |o| o.saturating_mul(3) / 2)));
            grown.min(cap.max(binding_size(want)))
        };
        let in_size = grow(self.chunk.as_ref().map(|c| c.inputs.size()), in_bytes);
        let out_size = grow(self.chunk.as_ref().map(|c| c.outputs.size()), out_bytes);
        self.chunk = None;
        let device = &self.ctx.device;
        let scope = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let chunk = ChunkBuffers {
            inputs: buffer(
                "inputs",
                in_size,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            ),
            outputs: buffer(
                "outputs",
                out_size,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            ),
            // The outputs, then the `done` word at the next 8-byte boundary.
            readback: buffer(
                "readback",
                out_size + 16,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!(
                "cannot allocate {:.1} MiB of chunk buffers on {}: {e}",
                (in_size + 2 * out_size) as f64 / 1048576.0,
                self.ctx.info.name
            )));
        }
        self.chunk = Some(chunk);
        Ok(())
    }

    /// Submits `encoder`, waits for it, and reads the first `bytes` of `buffer` (a MAP_READ buffer).
    fn submit_and_read(
        &self,
        encoder: wgpu::CommandEncoder,
        buffer: &wgpu::Buffer,
        bytes: u64,
    ) -> Result<Vec<u8>> {
        let index = self.ctx.queue.submit([encoder.finish()]);
        let slice = buffer.slice(..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait(index)?;
        match rx.try_recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                return Err(Error::Gpu(format!(
                    "cannot read results back from {}: {e}",
                    self.ctx.info.name
                )))
            }
            Err(_) => {
                self.ctx.check()?;
                return Err(Error::Gpu(format!(
                    "results from {} never became readable",
                    self.ctx.info.name
                )));
            }
        }
        let values = {
            let view = slice.get_mapped_range().map_err(|e| {
                Error::Gpu(format!("cannot map results on {}: {e}", self.ctx.info.name))
            })?;
            view.to_vec()
        };
        buffer.unmap();
        Ok(values)
    }

    /// Blocks until submission `index` is done; device loss and recorded errors become `Error::Gpu`.
    fn wait(&self, index: wgpu::SubmissionIndex) -> Result<()> {
        self.ctx
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| Error::Gpu(format!("waiting for {}: {e}", self.ctx.info.name)))?;
        self.ctx.check()
    }

    /// Advances sub-batch `s` by `steps` steps from sample `k0` of the caller's chunk of `total` steps.
    fn run_piece(
        &mut self,
        s: usize,
        k0: usize,
        steps: usize,
        total: usize,
        inputs: &[f64],
        outputs: &mut [f64],
    ) -> Result<()> {
        let spec = &self.spec;
        let (n, m, p) = (spec.n_modes, spec.n_inputs, spec.n_outputs());
        let precision = self.ctx.precision;
        let cases = self.subs[s].cases.clone();
        let b = cases.len();
        // This piece's samples k0 ..= k0 + steps of these cases, [case][sample][channel].
        let piece_inputs = cases.clone().flat_map(|c| {
            let start = (c * (total + 1) + k0) * m;
            inputs[start..start + (steps + 1) * m].iter().copied()
        });
        let in_bytes = to_bytes(piece_inputs, precision);
        let out_bytes = (b * steps * p) as u64 * real_bytes(precision);
        self.ensure_chunk_buffers(in_bytes.len() as u64, out_bytes)?;
        let chunk = self
            .chunk
            .as_ref()
            .expect("ensure_chunk_buffers leaves buffers");
        let sub = &self.subs[s];
        let params = Params {
            n_cases: b as u32,
            n_modes: n as u32,
            n_inputs: m as u32,
            n_outputs: p as u32,
            steps: steps as u32,
            phi_in_stride: if sub.phi_in.is_some() {
                (m * n) as u32
            } else {
                0
            },
            phi_out_stride: if sub.phi_out.is_some() {
                (p * n) as u32
            } else {
                0
            },
            pad: 0,
        };
        let queue = &self.ctx.queue;
        let shared = &self.shared;
        queue.write_buffer(&shared.params, 0, bytemuck::bytes_of(&params));
        queue.write_buffer(&shared.done, 0, &u32::MAX.to_le_bytes());
        if !in_bytes.is_empty() {
            queue.write_buffer(&chunk.inputs, 0, &in_bytes);
        }
        let bound = Bound {
            params: &shared.params,
            coef: &sub.coef,
            state: &sub.state,
            inputs: &chunk.inputs,
            outputs: &chunk.outputs,
            phi_in: sub
                .phi_in
                .as_ref()
                .or(shared.phi_in.as_ref())
                .expect("shapes are shared or per case"),
            phi_out: sub
                .phi_out
                .as_ref()
                .or(shared.phi_out.as_ref())
                .expect("shapes are shared or per case"),
            quantity: &shared.quantity,
            done: &shared.done,
        };
        let entries = bound.entries();
        let device = &self.ctx.device;
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("modal_step"),
            layout: &self.ctx.layout,
            entries: &entries,
        });
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("modal_step"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("modal_step"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            // One workgroup per case, folded into two dimensions past the per-dimension limit.
            let per_dim = self.ctx.limits.max_compute_workgroups_per_dimension.max(1) as usize;
            let x = b.min(per_dim);
            pass.dispatch_workgroups(x as u32, b.div_ceil(x) as u32, 1);
        }
        if out_bytes > 0 {
            encoder.copy_buffer_to_buffer(&chunk.outputs, 0, &chunk.readback, 0, out_bytes);
        }
        let done_at = out_bytes.div_ceil(8) * 8;
        encoder.copy_buffer_to_buffer(&self.shared.done, 0, &chunk.readback, done_at, 4);
        let bytes = self.submit_and_read(encoder, &chunk.readback, done_at + 8)?;
        let at = done_at as usize;
        let done = u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
        if done as usize != steps {
            return Err(Error::Gpu(format!(
                "{} stopped the shader after {done} of {steps} steps (a driver loop limit or watchdog); \
                 results of this chunk are incomplete",
                self.ctx.info.name
            )));
        }
        let values = from_bytes(&bytes[..out_bytes as usize], precision);
        // Scatter [case][k][row] of the piece into the caller's [case][k0 + k][row].
        for (local, c) in cases.enumerate() {
            for k in 0..steps {
                let src = (local * steps + k) * p;
                let dst = (c * total + k0 + k) * p;
                outputs[dst..dst + p].copy_from_slice(&values[src..src + p]);
            }
        }
        Ok(())
    }
}

/// The memory estimate of a batch above [`super::NOTE_ESTIMATE_ABOVE_BYTES`], as a note.
fn memory_notes(ctx: &Context, spec: &BatchSpec, split: &plan::SplitPlan) -> Vec<String> {
    let precision = ctx.precision;
    let resident = plan::resident_bytes(spec, precision);
    let chunk_1k = plan::chunk_bytes(spec, precision, split.max_cases, 1000);
    if resident + chunk_1k <= super::NOTE_ESTIMATE_ABOVE_BYTES {
        return Vec::new();
    }
    vec![format!(
        "GPU batch of {} cases x {} modes ({precision}) needs about {:.1} MiB resident on {} \
         plus {:.1} MiB per 1000-step chunk, in {} sub-batch(es)",
        spec.n_cases,
        spec.n_modes,
        resident as f64 / 1048576.0,
        ctx.info.name,
        chunk_1k as f64 / 1048576.0,
        split.subs.len()
    )]
}

/// Most steps one dispatch may run: the knob, else half llvmpipe's loop cap (for margin;
/// the `done` check catches an estimate that is still short), else no limit.
fn steps_per_dispatch_limit(
    ctx: &Context,
    spec: &BatchSpec,
    variant: &ShaderVariant,
    knob: Option<usize>,
) -> usize {
    if let Some(k) = knob {
        k.min(u32::MAX as usize)
    } else if ctx.is_llvmpipe() {
        let per_step =
            variant.loop_iterations_per_step(spec.n_inputs as u32, spec.n_outputs() as u32);
        let prologue = 2 * per_step;
        ((super::LLVMPIPE_LOOP_LIMIT / 2).saturating_sub(prologue) / per_step).max(1) as usize
    } else {
        u32::MAX as usize
    }
}

/// The resident buffers of the sub-batch of `cases`: coefficients (`coefs` is the whole
/// batch's, [`BatchSpec::packed_coefficients`]), states at rest, and per-case shapes.
fn upload_sub_batch(
    up: &Uploader<'_>,
    spec: &BatchSpec,
    coefs: &[[f64; coef::COUNT]],
    cases: Range<usize>,
) -> SubBatch {
    let (n, m, p) = (spec.n_modes, spec.n_inputs, spec.n_outputs());
    let modes = cases.start * n..cases.end * n;
    let coef = up.reals("coefficients", coefs[modes].iter().flatten().copied());
    let state = up.bytes(
        "state",
        &to_bytes(std::iter::repeat_n(0.0, 2 * cases.len() * n), up.precision),
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    );
    let per_case = |shapes: &Shapes, rows: usize, label: &str| match shapes {
        Shapes::PerCase(v) => {
            let r = cases.start * rows * n..cases.end * rows * n;
            Some(up.reals(label, v[r].iter().copied()))
        }
        Shapes::Shared(_) => None,
    };
    SubBatch {
        phi_in: per_case(&spec.phi_in, m, "phi_in"),
        phi_out: per_case(&spec.phi_out, p, "phi_out"),
        cases,
        coef,
        state,
    }
}

/// The buffers all sub-batches share: shared shapes, output kinds, `Params` and `done`.
fn upload_shared(up: &Uploader<'_>, spec: &BatchSpec) -> SharedBuffers {
    let shared = |shapes: &Shapes, label: &str| match shapes {
        Shapes::Shared(v) => Some(up.reals(label, v.iter().copied())),
        Shapes::PerCase(_) => None,
    };
    let codes: Vec<u32> = spec.quantities.iter().map(|q| q.code()).collect();
    SharedBuffers {
        phi_in: shared(&spec.phi_in, "phi_in (shared)"),
        phi_out: shared(&spec.phi_out, "phi_out (shared)"),
        quantity: up.bytes(
            "quantity",
            bytemuck::cast_slice(&codes),
            wgpu::BufferUsages::STORAGE,
        ),
        params: up.empty(
            "params",
            std::mem::size_of::<Params>() as u64,
            wgpu::BufferUsages::UNIFORM,
        ),
        done: up.empty(
            "done",
            16,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        ),
    }
}

/// Workgroup size, modes per invocation and reduction layout for `spec` on this device.
fn choose_variant(ctx: &Context, spec: &BatchSpec, subgroups: bool) -> ShaderVariant {
    let l = &ctx.limits;
    let cap = floor_pow2(
        MAX_WORKGROUP
            .min(l.max_compute_invocations_per_workgroup)
            .min(l.max_compute_workgroup_size_x),
    );
    let n = spec.n_modes as u32;
    let workgroup_size = n.max(1).next_power_of_two().min(cap);
    let modes_per_invocation = n.div_ceil(workgroup_size);
    let slots = if subgroups {
        workgroup_size
            .div_ceil(ctx.info.subgroup_min_size.max(1))
            .max(1)
    } else {
        workgroup_size
    };
    // Use at most half the workgroup memory for the partial sums (leaves room for occupancy).
    let row_bytes = u64::from(slots) * real_bytes(ctx.precision);
    let budget = u64::from(l.max_compute_workgroup_storage_size / 2).max(row_bytes);
    let rows_per_pass = (budget / row_bytes).clamp(1, spec.n_outputs().max(1) as u64) as u32;
    ShaderVariant {
        precision: ctx.precision,
        workgroup_size,
        modes_per_invocation,
        rows_per_pass,
        slots,
        subgroups,
    }
}

impl Batch for GpuBatch {
    fn spec(&self) -> &BatchSpec {
        &self.spec
    }

    fn advance(&mut self, steps: usize, inputs: &[f64], outputs: &mut [f64]) -> Result<()> {
        check_advance_lengths(&self.spec, steps, inputs, outputs)?;
        self.ctx.check()?;
        if steps == 0 {
            return Ok(());
        }
        let piece = plan::piece_steps(
            &self.spec,
            self.ctx.precision,
            self.max_binding,
            self.max_cases,
        )
        .min(self.max_steps_per_dispatch);
        let mut k0 = 0;
        while k0 < steps {
            let k = piece.min(steps - k0);
            for s in 0..self.subs.len() {
                self.run_piece(s, k0, k, steps, inputs, outputs)?;
            }
            k0 += k;
        }
        Ok(())
    }

    fn state(&mut self) -> Result<Vec<f64>> {
        self.ctx.check()?;
        let n = self.spec.n_modes;
        let mut out = Vec::with_capacity(2 * self.spec.n_cases * n);
        for sub in &self.subs {
            let bytes = (2 * sub.cases.len() * n) as u64 * real_bytes(self.ctx.precision);
            let readback = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("state readback"),
                size: binding_size(bytes),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut encoder =
                self.ctx
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("state"),
                    });
            encoder.copy_buffer_to_buffer(&sub.state, 0, &readback, 0, bytes);
            out.extend(from_bytes(
                &self.submit_and_read(encoder, &readback, bytes)?,
                self.ctx.precision,
            ));
        }
        Ok(out)
    }

    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        let n = self.spec.n_modes;
        let want = 2 * self.spec.n_cases * n;
        if state.len() != want {
            return Err(Error::input(
                "set_state",
                format!("has {} values, expected {want}", state.len()),
            ));
        }
        self.ctx.check()?;
        for sub in &self.subs {
            let part = &state[2 * sub.cases.start * n..2 * sub.cases.end * n];
            self.ctx.queue.write_buffer(
                &sub.state,
                0,
                &to_bytes(part.iter().copied(), self.ctx.precision),
            );
        }
        // Flush the writes now so that a failure shows here rather than at the next chunk.
        let index = self.ctx.queue.submit([]);
        self.wait(index)
    }

    fn notes(&self) -> Vec<String> {
        self.notes.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_conversions_round_trip() {
        let v = [0.0, -1.5, 1e-30, 3.25e8];
        assert_eq!(
            from_bytes(&to_bytes(v.iter().copied(), Precision::F64), Precision::F64),
            v
        );
        let back = from_bytes(&to_bytes(v.iter().copied(), Precision::F32), Precision::F32);
        for (a, b) in v.iter().zip(&back) {
            // f32 keeps 24 bits: relative error at most 2^-24.
            assert!((a - b).abs() <= a.abs() * 6e-8, "{a} {b}");
        }
    }

    #[test]
    fn sizes_and_powers() {
        assert_eq!(binding_size(0), 16);
        assert_eq!(binding_size(17), 24);
        assert_eq!(floor_pow2(1), 1);
        assert_eq!(floor_pow2(255), 128);
        assert_eq!(floor_pow2(256), 256);
    }
}
