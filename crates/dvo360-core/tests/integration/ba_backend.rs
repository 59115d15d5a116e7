//! A backend that reduces the normal equations on its own side gives the CPU path's results bit for bit.

use dvo360_core::Result;
use dvo360_core::ba::{
    AssemblyInput, BaParams, BundleAdjuster, CostSummary, CpuAssembly, HessianAssembly, NormalEquations,
    Patch, PatchColumns, ReducedSystem, retract,
};
use dvo360_core::lie::Se3;
use dvo360_synth::synthetic::{BaProblemData, BaSpec};

/// The CPU assembly behind the device-side entry points: reduces and retracts itself, on the CPU.
#[derive(Default)]
struct ReducingCpu {
    inner: CpuAssembly,
    system: NormalEquations,
    reduced: ReducedSystem,
    step_depths: Vec<f64>,
    reductions: usize,
}

impl HessianAssembly for ReducingCpu {
    fn linearize(&mut self, input: &AssemblyInput<'_>, out: &mut NormalEquations) -> Result<()> {
        self.inner.linearize(input, out)
    }

    fn cost(&mut self, input: &AssemblyInput<'_>) -> Result<CostSummary> {
        self.inner.cost(input)
    }

    fn reduce(
        &mut self,
        input: &AssemblyInput<'_>,
        depth_damping: f64,
        out: &mut ReducedSystem,
    ) -> Result<bool> {
        self.inner.linearize(input, &mut self.system)?;
        self.reduced.reduce(&self.system, depth_damping);
        out.clone_from(&self.reduced);
        self.reductions += 1;
        Ok(true)
    }

    fn back_substitute(
        &mut self,
        step_poses: &[f64],
        params: &BaParams,
        columns: &PatchColumns,
        poses: &mut [Se3],
        patches: &mut [Patch],
    ) -> Result<bool> {
        if !self
            .reduced
            .back_substitute(&self.system, step_poses, &mut self.step_depths)
        {
            return Ok(false);
        }
        retract(step_poses, &self.step_depths, columns, poses, patches, params);
        Ok(true)
    }
}

#[test]
fn a_backend_that_reduces_itself_gives_the_cpu_path_bit_for_bit() {
    for (seed, t0) in [(1, 2), (2, 0), (3, 12)] {
        let data = BaProblemData::generate(&BaSpec {
            seed,
            seam_fraction: 0.1,
            ..BaSpec::default()
        });
        let frames = data.poses_true.len();
        let mut params = BaParams::new(t0, frames);
        params.iterations = 3;
        let (mut poses_a, mut patches_a) = data.perturbed(t0.min(frames), 0.03, 0.05, 0.3, seed);
        let (mut poses_b, mut patches_b) = (poses_a.clone(), patches_a.clone());
        let mut plain = BundleAdjuster::new();
        let mut reducing = BundleAdjuster::with_assembly(ReducingCpu::default());
        let a = plain
            .run(
                &data.intrinsics,
                &mut poses_a,
                &mut patches_a,
                data.observations(),
                &params,
            )
            .unwrap();
        let b = reducing
            .run(
                &data.intrinsics,
                &mut poses_b,
                &mut patches_b,
                data.observations(),
                &params,
            )
            .unwrap();
        assert_eq!(a, b, "seed {seed}");
        assert_eq!(reducing.assembly_mut().reductions, 3);
        assert_eq!(poses_a, poses_b, "seed {seed}");
        assert_eq!(patches_a, patches_b, "seed {seed}");
        assert_eq!(plain.last_reduced().s, reducing.last_reduced().s);
    }
}
