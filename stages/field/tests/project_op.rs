//! The custom projection op: forward equals the operator, backward equals its exact adjoint
//! (checked against finite differences of a scalar loss), and the sparse samplers are adjoint.

use std::sync::Arc;

use burn::prelude::*;
use sdt_field::operator::{
    AxisymmetricSampler, GridSampler, LinearOperator, SharedOperator, SparseOperator, Upsampling,
    ray_operator, voxel_operator,
};
use sdt_field::project_op::{OperatorBatch, backproject, project};
use sdt_xray::{ConeBeam, Detector, Geometry, ParallelBeam, VolumeGrid};

fn grid() -> VolumeGrid {
    VolumeGrid::covering(1.0, 2.0, 8, 8, 10)
}

fn cone(grid: &VolumeGrid) -> Geometry {
    Geometry::Cone(ConeBeam {
        angles: vec![0.3, 1.9],
        detector: Detector {
            du: 0.35,
            dv: 0.3,
            ..Detector::matching(grid)
        },
        source_distance: 4.0,
        detector_distance: 2.0,
    })
}

fn pseudo(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|i| {
            (((i as u32).wrapping_mul(2654435761).wrapping_add(seed) >> 8) % 1000) as f32 / 1000.0
                - 0.3
        })
        .collect()
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(*x) * f64::from(*y))
        .sum()
}

fn adjoint_gap(op: &dyn LinearOperator) -> f64 {
    let x = pseudo(op.domain_len(), 1);
    let y = pseudo(op.range_len(), 7);
    let mut ax = vec![0.0; op.range_len()];
    let mut aty = vec![0.0; op.domain_len()];
    op.forward(&x, &mut ax);
    op.adjoint(&y, &mut aty);
    let (l, r) = (dot(&ax, &y), dot(&x, &aty));
    (l - r).abs() / l.abs().max(r.abs())
}

#[test]
fn sparse_samplers_have_exact_adjoints() {
    let g = grid();
    let geo = cone(&g);
    let axi = AxisymmetricSampler::new(&g, 5, 1.0);
    let a = ray_operator(&geo, &g, 1, &axi, 0.5);
    assert!(a.nnz() > 0);
    assert!(adjoint_gap(&a) < 1e-6, "{}", adjoint_gap(&a));
    let up = voxel_operator(
        &g,
        &GridSampler {
            grid: g,
            cells: [5, 4, 4],
        },
    );
    assert!(adjoint_gap(&up) < 1e-6);
}

#[test]
fn the_separable_upsampling_is_the_trilinear_sampler_at_the_voxel_centres() {
    // Non-cubic voxels, coarse grids finer and coarser than the volume along different axes,
    // and a single cell (constant along that axis).
    let g = VolumeGrid::covering(1.0, 2.0, 9, 8, 13);
    for cells in [[5, 4, 4], [7, 3, 11], [1, 8, 2]] {
        let sparse = voxel_operator(&g, &GridSampler { grid: g, cells });
        let fast = Upsampling::new(&g, cells);
        assert_eq!(fast.domain_len(), sparse.domain_len());
        assert_eq!(fast.range_len(), sparse.range_len());
        let x = pseudo(sparse.domain_len(), 3);
        let y = pseudo(sparse.range_len(), 5);
        let (mut a, mut b) = (vec![0.0; g.len()], vec![0.0; g.len()]);
        sparse.forward(&x, &mut a);
        fast.forward(&x, &mut b);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-6, "{cells:?}: forward {p} vs {q}");
        }
        let (mut a, mut b) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        sparse.adjoint(&y, &mut a);
        fast.adjoint(&y, &mut b);
        for (p, q) in a.iter().zip(&b) {
            assert!(
                (p - q).abs() < 1e-5 * p.abs().max(1.0),
                "{cells:?}: adjoint {p} vs {q}"
            );
        }
        assert!(adjoint_gap(&fast) < 1e-6, "{}", adjoint_gap(&fast));
    }
}

#[test]
fn ray_marched_profile_matches_a_chord_length() {
    // A uniform cylinder of attenuation 1 and radius 1: the central parallel ray crosses 2·1.
    let g = VolumeGrid::covering(1.0, 2.0, 32, 32, 8);
    let geo = Geometry::Parallel(ParallelBeam {
        angles: vec![0.7],
        detector: Detector {
            du: 1.0 / 16.0,
            ..Detector::matching(&g)
        },
    });
    let axi = AxisymmetricSampler::new(&g, 17, 1.0);
    let a = ray_operator(&geo, &g, 0, &axi, 0.25);
    let ones = vec![1.0f32; axi.nz * axi.nr];
    let mut y = vec![0.0f32; a.range_len()];
    a.forward(&ones, &mut y);
    let det = geo.detector();
    for iu in [3usize, 10, 16, 20, 28] {
        let u = det.u_centre(iu);
        let chord = 2.0 * (1.0 - u * u).max(0.0).sqrt();
        let got = f64::from(y[4 * det.nu + iu]);
        assert!((got - chord).abs() < 0.02, "u = {u}: {got} vs {chord}");
    }
}

fn small_batch() -> (OperatorBatch, Vec<SharedOperator>) {
    let g = grid();
    let geo = cone(&g);
    let axi = AxisymmetricSampler::new(&g, 5, 1.0);
    let ops: Vec<SharedOperator> = (0..2)
        .map(|v| Arc::new(ray_operator(&geo, &g, v, &axi, 0.5)) as SharedOperator)
        .collect();
    (OperatorBatch::new(ops.clone()), ops)
}

#[test]
fn forward_op_equals_the_operator() {
    let device = Device::flex();
    let (batch, ops) = small_batch();
    let n = ops[0].domain_len();
    let x = pseudo(2 * n, 3);
    let t = Tensor::<2>::from_data(TensorData::new(x.clone(), [2, n]), &device);
    let y: Vec<f32> = project(t, &batch).into_data().try_to_vec::<f32>().unwrap();
    let m = ops[0].range_len();
    for (i, op) in ops.iter().enumerate() {
        let mut want = vec![0.0; m];
        op.forward(&x[i * n..(i + 1) * n], &mut want);
        assert_eq!(&y[i * m..(i + 1) * m], &want[..]);
    }
    let back: Vec<f32> = backproject(
        Tensor::from_data(TensorData::new(y.clone(), [2, m]), &device),
        &batch,
    )
    .into_data()
    .try_to_vec::<f32>()
    .unwrap();
    let mut want = vec![0.0; n];
    ops[1].adjoint(&y[m..], &mut want);
    assert_eq!(&back[n..], &want[..]);
}

/// L(x) = Σ w ⊙ (A x)²: its gradient 2 Aᵀ(w ⊙ A x) through the custom backward op must match
/// central finite differences.
#[test]
fn backward_op_matches_finite_differences() {
    let device = Device::flex().autodiff();
    let (batch, ops) = small_batch();
    let n = ops[0].domain_len();
    let m = ops[0].range_len();
    let x0: Vec<f32> = pseudo(2 * n, 11);
    let w: Vec<f32> = pseudo(2 * m, 5).iter().map(|v| v + 0.5).collect();
    let wt = Tensor::<2>::from_data(TensorData::new(w.clone(), [2, m]), &device);
    let loss_of = |x: &[f32]| -> f64 {
        let mut s = 0.0;
        for (i, op) in ops.iter().enumerate() {
            let mut y = vec![0.0; m];
            op.forward(&x[i * n..(i + 1) * n], &mut y);
            s += y
                .iter()
                .zip(&w[i * m..(i + 1) * m])
                .map(|(a, b)| f64::from(*b) * f64::from(*a).powi(2))
                .sum::<f64>();
        }
        s
    };
    let x = Tensor::<2>::from_data(TensorData::new(x0.clone(), [2, n]), &device).require_grad();
    let y = project(x.clone(), &batch);
    let loss = (y.clone() * y * wt).sum();
    let grads = loss.backward();
    let g: Vec<f32> = x
        .grad(&grads)
        .expect("gradient")
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let h = 1e-2f32;
    let mut checked = 0;
    for idx in (0..2 * n).step_by(7) {
        let mut xp = x0.clone();
        xp[idx] += h;
        let mut xm = x0.clone();
        xm[idx] -= h;
        let fd = (loss_of(&xp) - loss_of(&xm)) / (2.0 * f64::from(h));
        let scale = fd.abs().max(1e-3);
        assert!(
            (f64::from(g[idx]) - fd).abs() < 1e-3 * scale + 1e-4,
            "index {idx}: autodiff {} vs fd {fd}",
            g[idx]
        );
        checked += 1;
    }
    assert!(checked > 5);
    // Composition with ordinary burn ops upstream: d/dθ of Σ A(θ·x) = ⟨Aᵀ1, x⟩.
    let theta = Tensor::<1>::from_data(TensorData::new(vec![1.5f32], [1]), &device).require_grad();
    let xs = Tensor::<2>::from_data(TensorData::new(x0.clone(), [2, n]), &device);
    let out = project(xs * theta.clone().unsqueeze_dim::<2>(0), &batch).sum();
    let gt: f32 = theta.grad(&out.backward()).unwrap().into_scalar();
    let mut expect = 0.0;
    for (i, op) in ops.iter().enumerate() {
        let mut at1 = vec![0.0; n];
        op.adjoint(&vec![1.0; m], &mut at1);
        expect += dot(&at1, &x0[i * n..(i + 1) * n]);
    }
    assert!(
        (f64::from(gt) - expect).abs() < 1e-4 * expect.abs().max(1.0),
        "{gt} vs {expect}"
    );
}

#[test]
fn operator_batch_rejects_mismatched_lengths() {
    let a: SharedOperator = Arc::new(SparseOperator::from_rows(3, vec![vec![(0, 1.0)]]));
    let b: SharedOperator = Arc::new(SparseOperator::from_rows(4, vec![vec![(0, 1.0)]]));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        OperatorBatch::new(vec![a, b])
    }));
    assert!(r.is_err());
}
