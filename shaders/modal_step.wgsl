// One chunk of steps of the diagonal modal equations of many cases.
//
// GPU twin of src/backend/reference/modal_step.rs, loop for loop.
//
// * One workgroup per case (workgroup id x + y * num_workgroups.x), WG
//   invocations; invocation `lid` owns modes lid, lid + WG, ... (MPI of them)
//   and keeps their states in registers for the whole chunk.
// * The time loop over the chunk's `steps` steps runs inside the shader.
// * Modal forces are formed here from the mode shapes and the chunk's input
//   samples; the force at the end of a step is the force at the start of the
//   next, so each sample is projected once.
// * Outputs are reduced over modes each step: per subgroup with subgroupAdd
//   where the adapter has subgroups, then over subgroups in workgroup memory;
//   or by a workgroup-memory tree where it has not.
//
// The Rust side (src/backend/gpu/shader.rs) specialises this one source:
// it rewrites the `alias real` line to f64 for double precision, sets the
// constants below, and for the subgroup variant uncomments the lines marked
// `//+sg` and drops the lines marked `//-sg`. As written, the file is the f32
// workgroup-only variant and is valid WGSL.
//
// No compensated sums are used: WGSL lets the compiler reassociate floating
// point arithmetic, which would silently undo them. Accuracy in f32 comes from
// the increment form instead: the state advances by x += E x + G0 f0 + G1 f1
// with E = F - I, so a slow, lightly damped mode keeps its damping (an F
// stored in f32 would round 1 - 2e-6 to a neighbour of 1).

alias real = f32;

const WG: u32 = 64u;     // invocations per workgroup
const MPI: u32 = 1u;     // modes per invocation, ceil(n_modes / WG)
const ROWS: u32 = 1u;    // output rows reduced per pass
const SLOTS: u32 = 64u;  // partial sums per row: WG (tree) or the most subgroups per workgroup

// Reals per (case, mode) in `coef`, and where each sits: E = F - I (row-major), G0, G1,
// 2 zeta omega, omega^2. The host's definition is src/backend/coef.rs; its tests check
// these constants against it (src/backend/gpu/contract.rs).
const NCOEF: u32 = 10u;
const C_E11: u32 = 0u;
const C_E12: u32 = 1u;
const C_E21: u32 = 2u;
const C_E22: u32 = 3u;
const C_G0Q: u32 = 4u;
const C_G0V: u32 = 5u;
const C_G1Q: u32 = 6u;
const C_G1V: u32 = 7u;
const C_TWO_ZETA_OMEGA: u32 = 8u;
const C_OMEGA_SQ: u32 = 9u;

// The uniform block and the bindings below are src/backend/gpu/contract.rs on the host
// (`params!`, `bindings!`), whose tests reflect this file and fail where the two differ.
struct Params {
    n_cases: u32,        // cases in this dispatch
    n_modes: u32,
    n_inputs: u32,
    n_outputs: u32,
    steps: u32,          // steps in this chunk; inputs hold steps + 1 samples per case
    phi_in_stride: u32,  // reals between the input shapes of consecutive cases (0: shared)
    phi_out_stride: u32, // reals between the output shapes of consecutive cases (0: shared)
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> coef: array<real>;          // [case][mode][NCOEF]
@group(0) @binding(2) var<storage, read_write> state: array<real>;   // [case][mode][q, q']
@group(0) @binding(3) var<storage, read> inputs: array<real>;        // [case][steps + 1][n_inputs]
@group(0) @binding(4) var<storage, read_write> outputs: array<real>; // [case][steps][n_outputs]
@group(0) @binding(5) var<storage, read> phi_in: array<real>;        // [case?][n_inputs][n_modes]
@group(0) @binding(6) var<storage, read> phi_out: array<real>;       // [case?][n_outputs][n_modes]
@group(0) @binding(7) var<storage, read> quantity: array<u32>;       // [n_outputs]: 0 q, 1 q', 2 q''
// Fewest steps any case completed; the host sets it to 0xffffffff before the dispatch and
// checks it afterwards, so a driver that cuts a long loop short (llvmpipe's loop limiter, a
// watchdog) is reported instead of leaving stale outputs.
@group(0) @binding(8) var<storage, read_write> done: array<atomic<u32>>;

var<workgroup> partial: array<real, ROWS * SLOTS>;

// Modal force of mode `i` of case `c` at input sample `s`: f = sum_j phi_in[j, i] u_j.
fn modal_force(c: u32, i: u32, s: u32) -> real {
    let n = params.n_modes;
    let m = params.n_inputs;
    let shape = c * params.phi_in_stride;
    let u = (c * (params.steps + 1u) + s) * m;
    var f = real(0.0);
    for (var j = 0u; j < m; j++) {
        f += phi_in[shape + j * n + i] * inputs[u + j];
    }
    return f;
}

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
//+sg     @builtin(subgroup_invocation_id) sg_lane: u32,
//+sg     @builtin(subgroup_id) sg_id: u32,
//+sg     @builtin(num_subgroups) sg_count: u32,
) {
    let c = wid.x + wid.y * nwg.x;
    // Uniform across the workgroup (one case per workgroup), so the barriers below stay uniform.
    if c >= params.n_cases {
        return;
    }
    let n = params.n_modes;
    let p = params.n_outputs;
    let steps = params.steps;
    let out_shape = c * params.phi_out_stride;

    var q: array<real, MPI>;
    var v: array<real, MPI>;
    var a: array<real, MPI>;
    var f0: array<real, MPI>;
    for (var j = 0u; j < MPI; j++) {
        let i = lid + j * WG;
        if i < n {
            let s = 2u * (c * n + i);
            q[j] = state[s];
            v[j] = state[s + 1u];
            f0[j] = modal_force(c, i, 0u);
        }
    }

    var k = 0u;
    for (; k < steps; k++) {
        for (var j = 0u; j < MPI; j++) {
            let i = lid + j * WG;
            if i < n {
                // Force at the end of the step.
                let f1 = modal_force(c, i, k + 1u);
                // Exact update in increment form: x += E x + G0 f0 + G1 f1.
                let b = (c * n + i) * NCOEF;
                let dq = coef[b + C_E11] * q[j] + coef[b + C_E12] * v[j] + coef[b + C_G0Q] * f0[j] + coef[b + C_G1Q] * f1;
                let dv = coef[b + C_E21] * q[j] + coef[b + C_E22] * v[j] + coef[b + C_G0V] * f0[j] + coef[b + C_G1V] * f1;
                q[j] = q[j] + dq;
                v[j] = v[j] + dv;
                a[j] = f1 - coef[b + C_TWO_ZETA_OMEGA] * v[j] - coef[b + C_OMEGA_SQ] * q[j];
                f0[j] = f1;
            }
        }
        // Outputs: sum over modes of phi_out[r, i] times q, q' or q'', ROWS rows per pass.
        for (var r0 = 0u; r0 < p; r0 += ROWS) {
            for (var r = 0u; r < ROWS; r++) {
                let row = r0 + r;
                var y = real(0.0);
                if row < p {
                    let code = quantity[row];
                    for (var j = 0u; j < MPI; j++) {
                        let i = lid + j * WG;
                        if i < n {
                            let x = select(select(a[j], v[j], code == 1u), q[j], code == 0u);
                            y += phi_out[out_shape + row * n + i] * x;
                        }
                    }
                }
                partial[r * SLOTS + lid] = y; //-sg
//+sg                 let t = subgroupAdd(y);
//+sg                 if sg_lane == 0u {
//+sg                     partial[r * SLOTS + sg_id] = t;
//+sg                 }
            }
            workgroupBarrier();
            for (var s = WG / 2u; s > 0u; s = s / 2u) { //-sg
                if lid < s { //-sg
                    for (var r = 0u; r < ROWS; r++) { //-sg
                        partial[r * SLOTS + lid] += partial[r * SLOTS + lid + s]; //-sg
                    } //-sg
                } //-sg
                workgroupBarrier(); //-sg
            } //-sg
            for (var r = lid; r < ROWS; r += WG) {
                let row = r0 + r;
                if row < p {
                    var y = partial[r * SLOTS]; //-sg
//+sg                     var y = real(0.0);
//+sg                     for (var g = 0u; g < sg_count; g++) {
//+sg                         y += partial[r * SLOTS + g];
//+sg                     }
                    outputs[(c * steps + k) * p + row] = y;
                }
            }
            // The next pass (or step) overwrites `partial`.
            workgroupBarrier();
        }
    }

    for (var j = 0u; j < MPI; j++) {
        let i = lid + j * WG;
        if i < n {
            let s = 2u * (c * n + i);
            state[s] = q[j];
            state[s + 1u] = v[j];
        }
    }
    if lid == 0u {
        atomicMin(&done[0], k);
    }
}
