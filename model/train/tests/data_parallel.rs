//! Data-parallel training (`scenefilter_train::data_parallel`, `train --devices`) on two
//! replicas of the CPU device (burn's CPU backend has one device; two replicas run the whole
//! mechanism: a thread per device, model forks, gradients moved to the main device and
//! summed, one optimizer step): the step's gradient is the gradient of the clip-weighted
//! mean loss, computed here a second way on one thread; a two-device run takes two clips
//! per step and resumes exactly; and device lists that cannot work are refused by name.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::prelude::*;

use scenefilter_data::carla::{Clip, ClipDataset, Split};
use scenefilter_net::device::cpu_device;
use scenefilter_net::SceneFilter;
use scenefilter_train::batch::make_batch;
use scenefilter_train::checkpoint::make_optimizer;
use scenefilter_train::config::{Regime, TrainArgs, TrainConfig};
use scenefilter_train::data_parallel::DataParallel;
use scenefilter_train::log::read_steps;
use scenefilter_train::trainer::{self, ResumeOptions, RunControl, RunOutcome};

mod common;
use common::{assert_same_losses, dataset, tiny_config};

/// burn's CPU device has one random generator for the process: the tests here seed it and
/// draw from it, so they run one at a time (in parallel, one test's draws shift another's
/// initial weights, and two runs meant to be equal are not).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Every float parameter of `model`, flattened, in visiting order.
fn parameters(model: &SceneFilter) -> Vec<f32> {
    struct Collect(Vec<f32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let data = param.val().into_data();
            self.0.extend(data.try_to_vec::<f32>().unwrap());
        }
    }
    let mut c = Collect(Vec::new());
    model.visit(&mut c);
    c.0
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The first `n` training clips of the tiny dataset and its config.
fn clips(root: &std::path::Path, n: usize) -> (TrainConfig, Vec<Clip>) {
    dataset(root, &[1, 2]);
    let mut config = tiny_config(Regime::E2e, root);
    config.fast_step = false;
    let ds = ClipDataset::for_split(root, Split::Train, config.clip_config().unwrap()).unwrap();
    let clips = (0..n).map(|i| ds.get(i).unwrap()).collect();
    (config, clips)
}

#[test]
fn two_replicas_give_the_gradient_of_the_mean_loss() {
    let _serial = one_at_a_time();
    let device = cpu_device().autodiff();
    step_matches_one_thread(device.clone(), device);
}

/// burn's wgpu backend, two devices (lavapipe: its `DefaultDevice` and its `Cpu` are two
/// devices on one adapter): the gradients really move between devices.
#[cfg(feature = "wgpu")]
#[test]
fn two_wgpu_devices_give_the_gradient_of_the_mean_loss() {
    let _serial = one_at_a_time();
    use burn::tensor::DeviceKind;
    // `Device::wgpu` opens on first use (another test of this process may have opened the
    // default device already, which `wgpu_options().init()` refuses).
    let main = Device::wgpu(DeviceKind::DefaultDevice);
    let second = Device::wgpu(DeviceKind::Cpu);
    assert_ne!(main, second, "two devices");
    step_matches_one_thread(main.autodiff(), second.autodiff());
}

/// Why the trainer sums gradients on the main device instead of burn's collective path
/// (`burn::tensor::distributed`): burn 0.22.1's wgpu runtime has no transport between
/// devices, so its `all_reduce` panics. When this test fails, burn has gained collectives on
/// wgpu, and `DistributedContext` (gradients all-reduced during backward) becomes usable.
#[cfg(feature = "wgpu")]
#[test]
fn burns_all_reduce_is_refused_on_wgpu() {
    use burn::tensor::distributed::{all_reduce, ReduceOperation};
    use burn::tensor::DeviceKind;
    let devices = vec![
        Device::wgpu(DeviceKind::DefaultDevice),
        Device::wgpu(DeviceKind::Cpu),
    ];
    let x = Tensor::<1>::ones([4], &devices[0]);
    let outcome = std::panic::catch_unwind(|| {
        all_reduce(x, ReduceOperation::Sum, devices.clone())
            .resolve()
            .into_data()
    });
    let panic = outcome.expect_err("all_reduce on wgpu");
    let message = scenefilter_net::device::panic_message(panic.as_ref());
    assert!(
        message.contains("no transport between its devices"),
        "{message}"
    );
}

/// One data-parallel step on `main` and `second`, one clip each, against the same step done
/// on one thread on `main` (each clip's loss halved, the gradients summed); then the errors.
fn step_matches_one_thread(main: Device, second: Device) {
    let tmp = tempfile::tempdir().unwrap();
    let (config, clips) = clips(tmp.path(), 3);
    let device = main.clone();
    device.seed(3);
    let model: SceneFilter = config.model_config().init(&device).unwrap();
    let lr = 1e-3;

    // One thread, one device: each clip's loss halved, the gradients summed.
    let mut reference_optimizer = make_optimizer(&config);
    let mut accumulator = GradientsAccumulator::<SceneFilter>::new();
    let mut reference_totals = Vec::new();
    for clip in &clips[..2] {
        let batch = make_batch(std::slice::from_ref(clip), &device).unwrap();
        let out = model
            .clone()
            .forward_sequence(batch.frames, batch.flows)
            .unwrap();
        let losses = config.loss.compute(&out, &batch.targets).unwrap();
        reference_totals.push(losses.values().total);
        let grads = GradientsParams::from_grads((losses.total * 0.5).backward(), &model);
        accumulator.accumulate(&model, grads);
    }
    let reference = reference_optimizer.step(lr, model.clone(), accumulator.grads());

    // Two replicas, one clip each, in parallel.
    let parallel = DataParallel::new(vec![main, second]).unwrap();
    assert_eq!(parallel.clips_per_step(1), 2);
    let mut optimizer = make_optimizer(&config);
    let step = parallel
        .gradients(&model, &config.loss, clips[..2].to_vec(), 1)
        .unwrap();
    assert_eq!(step.clips, 2);
    let mean = (reference_totals[0] + reference_totals[1]) / 2.0;
    assert!(
        (step.losses.total - mean).abs() <= 1e-5 * mean.abs(),
        "{} vs the mean {mean} of {reference_totals:?}",
        step.losses.total
    );
    let stepped = optimizer.step(lr, model.clone(), step.grads);

    let before = parameters(&model);
    let want = parameters(&reference);
    let got = parameters(&stepped);
    let moved = max_abs_diff(&before, &want);
    assert!(moved > 1e-5, "the reference step moved nothing ({moved})");
    let diff = max_abs_diff(&want, &got);
    assert!(
        diff <= 1e-5,
        "two replicas vs one thread: max |diff| {diff} (the step moved weights by up to {moved})"
    );

    // The second clip matters: a step on the first alone lands elsewhere.
    let mut alone_optimizer = make_optimizer(&config);
    let alone = parallel
        .gradients(&model, &config.loss, clips[..1].to_vec(), 1)
        .unwrap();
    let alone = alone_optimizer.step(lr, model.clone(), alone.grads);
    assert!(max_abs_diff(&parameters(&alone), &got) > 1e-6);

    // More clips than the devices take is refused by name; the workers keep working.
    let err = parallel
        .gradients(&model, &config.loss, clips.clone(), 1)
        .err()
        .expect("3 clips on 2 devices of 1 clip each");
    assert!(err.to_string().contains("1 to 2 clips"), "{err}");
    // A shard that cannot be batched (clips of two sizes) is an error naming the clip.
    let mut odd = clips[1].clone();
    odd.frames -= 1;
    let err = parallel
        .gradients(&model, &config.loss, vec![clips[0].clone(), odd], 2)
        .err()
        .expect("clips of two lengths in one shard");
    assert!(err.to_string().contains("but the batch is"), "{err}");
    let again = parallel
        .gradients(&model, &config.loss, clips[..2].to_vec(), 1)
        .unwrap();
    assert!((again.losses.total - step.losses.total).abs() <= 1e-6);
}

#[test]
fn a_two_device_run_takes_two_clips_a_step_and_resumes_exactly() {
    let _serial = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset(&data, &[1, 2]);
    let mut config = tiny_config(Regime::E2e, &data);
    config.epochs = 2;
    config.devices = vec![0, 1];
    config.fast_step = false;
    config.checkpoint_every = 1;
    let replicas = RunControl {
        devices: Some(vec![cpu_device(), cpu_device()]),
        ..RunControl::default()
    };

    let whole = tmp.path().join("whole");
    let outcome = trainer::start(&whole, config.clone(), &replicas).unwrap();
    // 6 training clips, 2 per step: 3 steps an epoch.
    assert_eq!(outcome, RunOutcome::Finished { steps: 6 });
    let a = read_steps(&whole.join("steps.csv")).unwrap();
    assert_eq!(a.len(), 6);
    assert!(a.iter().all(|r| r.clips == 2), "{a:?}");

    let parts = tmp.path().join("parts");
    let stop = RunControl {
        stop_after_steps: Some(2),
        ..replicas.clone()
    };
    let outcome = trainer::start(&parts, config.clone(), &stop).unwrap();
    assert!(
        matches!(outcome, RunOutcome::Stopped { steps: 2, .. }),
        "{outcome:?}"
    );
    let outcome = trainer::resume(&parts, &ResumeOptions::default(), &replicas).unwrap();
    assert_eq!(outcome, RunOutcome::Finished { steps: 6 });
    let b = read_steps(&parts.join("steps.csv")).unwrap();
    assert_eq!(b.len(), 6);
    assert_same_losses(&a, &b, 1e-5);
}

#[test]
fn device_lists_that_cannot_work_are_refused_by_name() {
    let _serial = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let base = TrainConfig::new(Regime::Pretrain, &data);
    let parse = |list: &str| {
        TrainArgs {
            devices: Some(list.into()),
            ..TrainArgs::default()
        }
        .apply(base.clone())
    };
    // On the command line, more than one device implies the burn step.
    let two = parse("0,1").unwrap();
    assert_eq!(two.devices, vec![0, 1]);
    assert!(!two.fast_step);
    assert!(parse("0").unwrap().fast_step);
    for (list, says) in [
        ("0,0", "listed twice"),
        ("0,x", "not a device index"),
        ("", "names no device"),
    ] {
        let err = parse(list).unwrap_err().to_string();
        assert!(
            err.contains(says) && err.contains("devices"),
            "{list}: {err}"
        );
    }

    // In a config file: repeats, an empty list, and the fast step on two devices.
    let mut config = base.clone();
    config.devices = vec![1, 1];
    config.fast_step = false;
    assert!(config
        .validate()
        .unwrap_err()
        .to_string()
        .contains("listed twice"));
    config.devices = vec![];
    assert!(config
        .validate()
        .unwrap_err()
        .to_string()
        .contains("names no device"));
    config.devices = vec![0, 1];
    config.fast_step = true;
    let err = config.validate().unwrap_err().to_string();
    assert!(
        err.contains("fast_step") && err.contains("2 devices"),
        "{err}"
    );

    // The CPU has one device: device 1 is named in the error, before anything is written.
    dataset(&data, &[1, 2]);
    let mut config = tiny_config(Regime::Pretrain, &data);
    config.devices = vec![0, 1];
    config.fast_step = false;
    let run = tmp.path().join("run");
    let err = trainer::start(&run, config, &RunControl::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("CPU device 1"), "{err}");
    assert!(!run.exists(), "nothing written for a run that cannot start");
}
