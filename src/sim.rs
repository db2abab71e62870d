//! Drivers: run a batch over a whole record in chunks and stream the outputs to sinks.
//!
//! Outputs are handed to the sink chunk by chunk (`[case][step][channel]`), so a run
//! of millions of steps never holds its whole history in memory.

use crate::backend::Batch;
use crate::error::Result;

/// Receives each chunk of outputs as it is computed.
pub trait OutputSink {
    /// `outputs` is `[case][steps][channel]` for steps `step0 + 1 ..= step0 + steps`.
    fn consume(&mut self, step0: usize, steps: usize, outputs: &[f64]) -> Result<()>;
}

impl<F: FnMut(usize, usize, &[f64]) -> Result<()>> OutputSink for F {
    fn consume(&mut self, step0: usize, steps: usize, outputs: &[f64]) -> Result<()> {
        self(step0, steps, outputs)
    }
}

/// Runs `batch` open loop for `total_steps` steps in chunks of at most `chunk` steps.
///
/// `inputs(step0, steps, buf)` fills `buf` (`[case][steps + 1][channel]`) with the input
/// samples at steps `step0 ..= step0 + steps`. `progress(done)` is called after each chunk.
pub fn run_open_loop(
    batch: &mut dyn Batch,
    total_steps: usize,
    chunk: usize,
    mut inputs: impl FnMut(usize, usize, &mut [f64]),
    sink: &mut dyn OutputSink,
    mut progress: impl FnMut(usize),
) -> Result<()> {
    let spec = batch.spec();
    let (b, m, p) = (spec.n_cases, spec.n_inputs, spec.n_outputs());
    let chunk = chunk.max(1);
    let mut inbuf = vec![0.0; b * (chunk + 1) * m];
    let mut outbuf = vec![0.0; b * chunk * p];
    let mut step0 = 0;
    while step0 < total_steps {
        let steps = chunk.min(total_steps - step0);
        let ib = &mut inbuf[..b * (steps + 1) * m];
        inputs(step0, steps, ib);
        let ob = &mut outbuf[..b * steps * p];
        batch.advance(steps, ib, ob)?;
        sink.consume(step0, steps, ob)?;
        step0 += steps;
        progress(step0);
    }
    Ok(())
}

/// Runs `batch` with a sampled feedback law closed every `control_steps` steps.
///
/// Each control period is one chunk. Before it, `inputs(step0, steps, buf)` fills the
/// open-loop channels (`[case][steps + 1][channel]`), then `control(step0, y, buf)`
/// reads the outputs `y` at the sample instant (`[case][channel]`, the last output of
/// the previous chunk, zero at the start) and writes its channels into `buf` (a
/// zero-order-hold command is the same value in all `steps + 1` samples; a filtered
/// one may vary). The backend keeps the states between chunks; only `y` and the
/// commands cross between the CPU and the backend.
#[allow(clippy::too_many_arguments)]
pub fn run_closed_loop(
    batch: &mut dyn Batch,
    total_steps: usize,
    control_steps: usize,
    mut inputs: impl FnMut(usize, usize, &mut [f64]),
    mut control: impl FnMut(usize, &[f64], &mut [f64]) -> Result<()>,
    sink: &mut dyn OutputSink,
    mut progress: impl FnMut(usize),
) -> Result<()> {
    let spec = batch.spec();
    let (b, m, p) = (spec.n_cases, spec.n_inputs, spec.n_outputs());
    let chunk = control_steps.max(1);
    let mut inbuf = vec![0.0; b * (chunk + 1) * m];
    let mut outbuf = vec![0.0; b * chunk * p];
    let mut y = vec![0.0; b * p];
    let mut step0 = 0;
    while step0 < total_steps {
        let steps = chunk.min(total_steps - step0);
        let ib = &mut inbuf[..b * (steps + 1) * m];
        inputs(step0, steps, ib);
        control(step0, &y, ib)?;
        let ob = &mut outbuf[..b * steps * p];
        batch.advance(steps, ib, ob)?;
        for c in 0..b {
            let last = &ob[(c * steps + steps - 1) * p..(c * steps + steps) * p];
            y[c * p..(c + 1) * p].copy_from_slice(last);
        }
        sink.consume(step0, steps, ob)?;
        step0 += steps;
        progress(step0);
    }
    Ok(())
}

/// A batch advanced one chunk at a time by its caller: the stepping of
/// [`run_closed_loop`] with the loop turned inside out, so that several batches (the MMC
/// predictor and truth) can advance in lockstep, each a chunk at a time.
///
/// Each [`advance`](Self::advance) fills the inputs (`[case][steps + 1][channel]`), lets the
/// control law read the outputs at the sample instant (the last output of the previous chunk,
/// zero at the start) and add its channels, advances the backend and returns the chunk's
/// outputs `[case][steps][channel]` for steps `step0 + 1 ..= step0 + steps`. The buffers are
/// one chunk long: nothing grows with the record.
pub struct Chunked {
    batch: Box<dyn crate::backend::Batch>,
    total: usize,
    step0: usize,
    inbuf: Vec<f64>,
    outbuf: Vec<f64>,
    y: Vec<f64>,
    /// Values of the latest chunk's outputs in `outbuf`.
    last_len: usize,
}

impl Chunked {
    /// Steps `batch` over `total_steps` steps in chunks of at most `max_chunk` steps.
    pub fn new(
        batch: Box<dyn crate::backend::Batch>,
        total_steps: usize,
        max_chunk: usize,
    ) -> Self {
        let spec = batch.spec();
        let (b, m, p) = (spec.n_cases, spec.n_inputs, spec.n_outputs());
        let chunk = max_chunk.max(1);
        Self {
            inbuf: vec![0.0; b * (chunk + 1) * m],
            outbuf: vec![0.0; b * chunk * p],
            y: vec![0.0; b * p],
            batch,
            total: total_steps,
            step0: 0,
            last_len: 0,
        }
    }

    /// Steps done so far (the step of the next chunk's first input sample).
    pub fn step0(&self) -> usize {
        self.step0
    }

    /// Whether the whole record has been stepped.
    pub fn done(&self) -> bool {
        self.step0 >= self.total
    }

    /// The batch's definition.
    pub fn spec(&self) -> &crate::backend::BatchSpec {
        self.batch.spec()
    }

    /// The outputs of the latest chunk, `[case][step][channel]` (empty before the first).
    pub fn outputs(&self) -> &[f64] {
        &self.outbuf[..self.last_len]
    }

    /// Heap bytes of the chunk buffers (the batch's own memory is the backend's).
    pub fn buffer_bytes(&self) -> usize {
        8 * (self.inbuf.len() + self.outbuf.len() + self.y.len())
    }

    /// Advances by `steps` (at most the chunk length and the steps left); returns
    /// `(step0, outputs)`.
    pub fn advance(
        &mut self,
        steps: usize,
        inputs: impl FnOnce(usize, usize, &mut [f64]),
        control: impl FnOnce(usize, &[f64], &mut [f64]) -> Result<()>,
    ) -> Result<(usize, &[f64])> {
        let spec = self.batch.spec();
        let (b, m, p) = (spec.n_cases, spec.n_inputs, spec.n_outputs());
        let chunk = self.outbuf.len() / (b * p).max(1);
        let steps = steps.min(chunk).min(self.total - self.step0);
        let step0 = self.step0;
        let ib = &mut self.inbuf[..b * (steps + 1) * m];
        inputs(step0, steps, ib);
        control(step0, &self.y, ib)?;
        let ob = &mut self.outbuf[..b * steps * p];
        self.batch.advance(steps, ib, ob)?;
        if steps > 0 {
            for c in 0..b {
                let last = &ob[(c * steps + steps - 1) * p..(c * steps + steps) * p];
                self.y[c * p..(c + 1) * p].copy_from_slice(last);
            }
        }
        self.step0 += steps;
        self.last_len = b * steps * p;
        Ok((step0, &self.outbuf[..self.last_len]))
    }
}
