//! `imfloco`: the command line. It parses arguments, loads files and calls the library
//! crates; the physics and the IMF live in `sim` and `imf`.

mod bench;
mod eval_cmd;
mod imf_cmd;
mod motion_cmd;
mod render_cmd;
mod train_cmd;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "imfloco",
    version,
    about = "Energy-efficient legged locomotion through impact-mitigation rewards"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Impact Mitigation Factor of a robot's feet: one configuration, or a batch of cases.
    Imf(ImfArgs),
    /// Train a policy: PPO with the config's reward structure (AMP, hand-crafted, ± IMF).
    Train(train_cmd::TrainArgs),
    /// Reference motion: synthetic gaits and retargeting of keypoint trajectories.
    Motion {
        #[command(subcommand)]
        cmd: motion_cmd::MotionCmd,
    },
    /// Evaluate a checkpoint: CoT per speed, velocity RMSE, power, plots (the paper's protocol).
    Eval(eval_cmd::EvalArgs),
    /// The paper's study: train and evaluate reward structures × terrains × seeds, or write it
    /// as a plan of jobs, or join the report from finished runs; writes report.md.
    Reproduce(eval_cmd::ReproduceArgs),
    /// One job of a study's plan (a line of `reproduce --plan`): train, resuming where it
    /// stopped, export the final actor, evaluate.
    Job(eval_cmd::JobArgs),
    /// Snapshots (PNG strip) and a GIF of a rollout, rendered offscreen by MuJoCo.
    Render(render_cmd::RenderArgs),
    /// Export a checkpoint's actor and observation normaliser: ONNX (`.onnx`), or a weights-only
    /// policy file (`.safetensors`) that `eval` reads.
    Export {
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Timings, as ratios measured in one run.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(clap::Args)]
pub struct ImfArgs {
    /// Robot model (MJCF .xml or URDF .urdf), for one configuration.
    #[arg(long, conflicts_with_all = ["cases", "models"])]
    pub model: Option<PathBuf>,
    /// Named keyframe of the model (MJCF `<key name=...>`), e.g. `stand`.
    #[arg(long, conflicts_with = "qpos")]
    pub pose: Option<String>,
    /// Full configuration: nq comma-separated numbers (base x y z, quaternion w x y z, joints).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub qpos: Option<Vec<f64>>,
    /// Foot frames (sites, bodies or URDF links); default: frames named *foot (or *toe).
    #[arg(long, value_delimiter = ',')]
    pub feet: Option<Vec<String>>,
    /// Replace the armature of every non-base joint (kg m²).
    #[arg(long)]
    pub armature: Option<f64>,
    /// Batch input: one JSON object per line.
    #[arg(long, requires = "models")]
    pub cases: Option<PathBuf>,
    /// Folder that holds the models the cases name.
    #[arg(long, requires = "cases")]
    pub models: Option<PathBuf>,
    /// Batch output (JSONL); default: standard output.
    #[arg(long, requires = "cases")]
    pub out: Option<PathBuf>,
    /// Floor of 1 − ξ in the reward −log(1 − ξ).
    #[arg(long, default_value_t = imf::DEFAULT_EPSILON)]
    pub epsilon: f64,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum PrecisionArg {
    F32,
    Bf16,
}

impl From<PrecisionArg> for learn::blas::Precision {
    fn from(p: PrecisionArg) -> Self {
        match p {
            PrecisionArg::F32 => Self::F32,
            PrecisionArg::Bf16 => Self::Bf16,
        }
    }
}

#[derive(Subcommand)]
enum BenchWhat {
    /// µs per 4-foot IMF against one physics step of the same model.
    Imf {
        /// Scene to time (a robot with ground); the robot inside must have a `stand` key.
        #[arg(long, default_value = "models/husky/scene_flat.xml")]
        model: PathBuf,
        /// Timed repetitions per sample.
        #[arg(long, default_value_t = 20000)]
        iters: usize,
    },
    /// Samples per second of the learner at the paper's sizes, and an iteration's time split.
    Learn {
        /// Configs whose training iteration is timed (split into simulation, inference and
        /// update), comma-separated; with more than one, each iteration's time is also given as
        /// a ratio to the last one's (by default AMP + IMF against the hand-crafted reward).
        #[arg(long, value_delimiter = ',', default_values = ["configs/amp_imf_flat.toml", "configs/hand_crafted_flat.toml"])]
        config: Vec<PathBuf>,
        #[arg(long, default_value_t = 256)]
        worlds: usize,
        /// A Python with torch: runs the PyTorch peer (scripts/bench_torch.py) in the same run.
        #[arg(long)]
        peer: Option<PathBuf>,
        /// The products' number format on both sides: f32, or bf16 (imfloco's `precision =
        /// "bf16"` option against the peer under `torch.autocast(dtype=torch.bfloat16)`); it
        /// also replaces the config's `[ppo]` and `[amp]` precision in the iteration's split.
        #[arg(long, value_enum, default_value = "f32")]
        precision: PrecisionArg,
        /// Instead: the learner's rates on oneMKL against the `gemm` crate, rounds alternating
        /// in child processes (the measurement behind `IMFLOCO_GEMM=auto`'s choice), f32.
        #[arg(long, conflicts_with_all = ["peer", "precision"])]
        backends: bool,
        /// Prints the learner's rates as one JSON line and stops (for `--backends`).
        #[arg(long, hide = true)]
        rates_only: bool,
    },
    /// Control steps per second of the environment against raw physics stepping.
    Env {
        /// Task config (TOML); default: the built-in hand-crafted flat configuration.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Numbers of worlds.
        #[arg(long, value_delimiter = ',', default_values_t = [64, 256, 1024])]
        worlds: Vec<usize>,
        /// Timed control steps per case.
        #[arg(long, default_value_t = 50)]
        steps: usize,
    },
}

fn export(checkpoint: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    eprintln!("{}", experiment::evaluation::export(checkpoint, out)?);
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // An IMFLOCO_GEMM that asks for what cannot be had is an error for every command, not a
    // silent fall-back.
    if let Err(e) = learn::blas::check() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Imf(args) => imf_cmd::run(&args),
        Command::Train(args) => train_cmd::run(&args).map(|_| ExitCode::SUCCESS),
        Command::Render(args) => render_cmd::run(&args).map(|_| ExitCode::SUCCESS),
        Command::Eval(args) => eval_cmd::run_eval(&args).map(|_| ExitCode::SUCCESS),
        Command::Reproduce(args) => eval_cmd::run_reproduce(&args).map(|report| {
            print!("{report}");
            ExitCode::SUCCESS
        }),
        Command::Job(args) => eval_cmd::run_job(&args).map(|_| ExitCode::SUCCESS),
        Command::Motion { cmd } => motion_cmd::run(&cmd).map(|_| ExitCode::SUCCESS),
        Command::Export { checkpoint, out } => export(&checkpoint, &out).map(|_| ExitCode::SUCCESS),
        Command::Bench { what: BenchWhat::Imf { model, iters } } => {
            bench::imf(&model, iters).map(|_| ExitCode::SUCCESS)
        }
        Command::Bench { what: BenchWhat::Learn { rates_only: true, worlds, precision, .. } } => {
            bench::learn_rates_json(worlds, precision.into()).map(|_| ExitCode::SUCCESS)
        }
        Command::Bench { what: BenchWhat::Learn { backends: true, worlds, .. } } => {
            bench::learn_backends(worlds).map(|_| ExitCode::SUCCESS)
        }
        Command::Bench { what: BenchWhat::Learn { config, worlds, peer, precision, .. } } => {
            bench::learn(&config, worlds, peer.as_deref(), precision.into()).map(|_| ExitCode::SUCCESS)
        }
        Command::Bench { what: BenchWhat::Env { config, worlds, steps } } => {
            bench::env(config.as_deref(), &worlds, steps).map(|_| ExitCode::SUCCESS)
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
