//! The `snowpen` command-line interface (see `docs/cli.md`).
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use snowpen::config::Config;
use snowpen::pipeline::{format_summary, Pipeline, RunOptions, RunRecord, RunSummary, Source};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// From a snow µCT volume to a simulated Snow Micro-Penetrometer force–depth curve.
#[derive(Parser, Debug)]
#[command(name = "snowpen", version, about, long_about = None)]
struct Cli {
    /// Run directory holding the stage cache (default: ./snowpen-run, ./snowpen-demo for `demo`).
    #[arg(long, global = true, value_name = "DIR")]
    workdir: Option<PathBuf>,
    /// No progress bars, no summary (errors are still printed).
    #[arg(long, short, global = true)]
    quiet: bool,
    /// Print a machine-readable JSON summary on stdout.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Debug, Clone, Default)]
struct ConfigArgs {
    /// TOML configuration file (one section per stage; see `snowpen config`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override one parameter: `--set section.key=value` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    set: Vec<String>,
}

/// The Slurm options of `sweep` and `study` (docs/cluster.md).
#[derive(clap::Args, Debug)]
struct SlurmArgs {
    /// Write Slurm jobs over this run directory (shared stages, an array of variant or run
    /// tasks, a collect job) into `<workdir>/sweeps/array-<id>/` or `<workdir>/studies/array-<id>/`
    /// (docs/cluster.md).
    #[arg(long)]
    slurm: bool,
    /// With `--slurm`: also submit the jobs (runs the directory's submit.sh, which calls sbatch).
    #[arg(long, requires = "slurm")]
    submit: bool,
    /// With `--slurm`: an extra or overriding sbatch option, long form, for every job or for one
    /// (`shared:`, `variants:`, `collect:` prefix), e.g. `--slurm-opt=--partition=short`,
    /// `--slurm-opt=variants:--time=02:00:00` (repeatable).
    #[arg(
        long = "slurm-opt",
        value_name = "[JOB:]--OPTION=VALUE",
        requires = "slurm",
        allow_hyphen_values = true
    )]
    slurm_opt: Vec<String>,
    /// With `--slurm`: variants (runs of a study) per array task (default 1), or `auto`: as many
    /// as make each task run about a minute or more by the time measured in the cache.
    #[arg(long, value_name = "N|auto", requires = "slurm")]
    slurm_batch: Option<String>,
    /// With `--slurm`: a shell file whose lines every job runs before snowpen (module loads,
    /// conda activation).
    #[arg(long, value_name = "FILE", requires = "slurm")]
    slurm_setup: Option<PathBuf>,
}

impl SlurmArgs {
    /// The writer's options.
    fn options(&self) -> Result<snowpen::commands::slurm::SlurmOptions> {
        let setup = match &self.slurm_setup {
            Some(f) => Some(
                std::fs::read_to_string(f)
                    .with_context(|| format!("cannot read --slurm-setup {}", f.display()))?,
            ),
            None => None,
        };
        let (batch, auto_batch) = match self.slurm_batch.as_deref().map(str::trim) {
            None => (None, false),
            Some("auto") => (None, true),
            Some(n) => (
                Some(n.parse::<usize>().map_err(|_| {
                    anyhow::anyhow!(
                        "--slurm-batch `{n}`: expected a number of variants per task or `auto`"
                    )
                })?),
                false,
            ),
        };
        Ok(snowpen::commands::slurm::SlurmOptions {
            opts: self.slurm_opt.clone(),
            batch,
            auto_batch,
            setup,
            exe: None,
        })
    }

    /// Prints what was written (the scripts with `--dry-run`) and submits with `--submit`.
    fn report(
        &self,
        cli: &Cli,
        scripts: &snowpen::commands::slurm::ArrayScripts,
        dry_run: bool,
    ) -> Result<ExitCode> {
        use snowpen::commands::slurm as sl;
        if cli.json {
            println!("{}", serde_json::to_string_pretty(scripts)?);
        } else if !cli.quiet || dry_run {
            print!("{}", sl::format_array(scripts, dry_run));
        }
        if self.submit && !dry_run {
            let out = sl::submit(&scripts.dir)?;
            if !cli.quiet && !cli.json {
                print!("{out}");
            }
        }
        Ok(ExitCode::SUCCESS)
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Import a volume into the run directory (the first stage only).
    Import {
        /// Volume file or slice directory (TIFF, PNG slices, MHD/NRRD, NPY, HDF5 with `--features hdf5`).
        input: PathBuf,
        /// Voxel edge length [µm] (required unless the file's header states it).
        #[arg(long, value_name = "UM")]
        voxel_size_um: Option<f64>,
        #[command(flatten)]
        cfg: ConfigArgs,
    },
    /// Run every stage on INPUT, reusing whatever is cached and fresh.
    Run {
        /// Volume file or slice directory.
        input: PathBuf,
        /// Voxel edge length [µm] (required unless the file's header states it).
        #[arg(long, value_name = "UM")]
        voxel_size_um: Option<f64>,
        #[command(flatten)]
        cfg: ConfigArgs,
        /// Stop after this stage.
        #[arg(long, value_name = "STAGE")]
        until: Option<String>,
    },
    /// (Re)run one stage (and whatever it needs) with the last run's configuration plus `--set`.
    Stage {
        /// Stage name (import/synth, segment, grains, packing, dem, post).
        name: String,
        /// Override one parameter (repeatable).
        #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
        set: Vec<String>,
        /// Recompute even if the cached output is fresh.
        #[arg(long)]
        force: bool,
    },
    /// What is cached for the last run's configuration: fresh or stale, and why; and for each
    /// sweep or study written with `--slurm`, which variants (runs) are done, running, queued
    /// or failed.
    Status,
    /// Generate a small synthetic sample and run the whole chain on it.
    Demo {
        #[command(flatten)]
        cfg: ConfigArgs,
    },
    /// Run variants on the cached packing: `--set dem.cohesion_pa=1e5,1e6,1e7 --set dem.friction=0.1,0.4`
    /// (cartesian product), with the last run's configuration; writes a summary table and overlay plot.
    ///
    /// The stages all variants share (a `dem.*` sweep: up to the packing) run once; then the
    /// variants run `--jobs` at a time, each with cores/jobs threads. Exit status 1 if any
    /// variant failed (the others still finish).
    Sweep {
        /// A swept parameter with its comma-separated values (repeatable).
        #[arg(
            long = "set",
            value_name = "SECTION.KEY=V1,V2,…",
            required_unless_present = "plan"
        )]
        set: Vec<String>,
        /// Variants run at once (default: min(variants, cores); cores from RAYON_NUM_THREADS or
        /// the machine). Results do not depend on it.
        #[arg(long, short, value_name = "N")]
        jobs: Option<usize>,
        /// Only tell, per variant, which stages are cached and which would be computed; with
        /// `--slurm`, print the job scripts instead of writing them.
        #[arg(long)]
        dry_run: bool,
        #[command(flatten)]
        slurm: SlurmArgs,
        /// Run the sweep of an array directory written by `--slurm` (its run record and `--set`
        /// lists) instead of the last run's.
        #[arg(long, value_name = "DIR")]
        plan: Option<PathBuf>,
        /// Run only part of the sweep and record it for `--collect`: `shared` (the stages every
        /// variant shares) or variant numbers (`3`, `1-4`, `2,5`; 1-based). What an array task runs.
        #[arg(long, value_name = "shared|K[-L],…", requires = "plan")]
        only: Option<String>,
        /// Write the summary table, plots and JSON from the records the `--only` runs left and
        /// the cache (computes nothing). What the collect job runs.
        #[arg(long, requires = "plan", conflicts_with = "only")]
        collect: bool,
    },
    /// Speed against error: run a study file's settings (reference, knob values, combinations)
    /// on each of its realisations (seeds or volumes) through the stage cache, `--jobs` at a
    /// time, and write the runs CSV, the table of errors with confidence intervals and the
    /// Pareto figure (docs/speed-vs-error.md). A rerun reuses every finished run.
    Study {
        /// The study file (TOML).
        file: PathBuf,
        /// Runs at once (default: min(runs, cores)). Results do not depend on it.
        #[arg(long, short, value_name = "N")]
        jobs: Option<usize>,
        /// Output directory (default: <workdir>/studies/<file stem>).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Only tell, per run, which stages are cached and which would be computed.
        #[arg(long)]
        dry_run: bool,
        /// Run only these runs (1-based, the order of the runs CSV: `3`, `1-4,7`) and write no
        /// outputs: one task of a cluster array; `snowpen study FILE` then collects them.
        #[arg(long, value_name = "shared|K[-L],…", conflicts_with_all = ["dry_run", "out"])]
        only: Option<String>,
        #[command(flatten)]
        slurm: SlurmArgs,
    },
    /// Run the penetration on an external packing (CSV form: spheres `x_m,y_m,z_m,r_m,clump`,
    /// bonds `clump_a,clump_b,area_m2`), then the SMP analysis of the simulated curve.
    Penetrate {
        /// Spheres CSV.
        #[arg(long, value_name = "S.csv")]
        spheres: PathBuf,
        /// Bonds CSV (optional: no bonds).
        #[arg(long, value_name = "B.csv")]
        bonds: Option<PathBuf>,
        /// Sphere pairs of a bond are those with a gap ≤ this [m], in addition to the
        /// round-off of the gap (a few ulps of the coordinates and radii, always allowed).
        #[arg(long, value_name = "M", default_value_t = 0.0)]
        bond_tolerance_m: f64,
        /// Run even if a listed bond finds no sphere pair (it is then left out; counted in
        /// the summary). Without it such a bond is an error.
        #[arg(long)]
        allow_lost_bonds: bool,
        /// Copy the force curve (CSV and SMP `.pnt`), plots and summaries here.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        #[command(flatten)]
        cfg: ConfigArgs,
    },
    /// Analyse SMP profiles (`.pnt`, or a `distance_mm,force_N` CSV such as a simulated curve):
    /// samples, shot-noise, P2015 and CR2020 CSVs and a plot per file.
    Smp {
        /// Input files (a directory stands for its .pnt and .csv files). Outputs are named
        /// `<stem>_…`; an input whose stem an earlier input already took gets `<stem>-2_…`,
        /// `<stem>-3_…` (first free number, in order).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "smp-out")]
        out: PathBuf,
        #[command(flatten)]
        cfg: ConfigArgs,
    },
    /// Print the configuration with every default (a starting `snowpen.toml`).
    Config {
        #[command(flatten)]
        cfg: ConfigArgs,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    snowpen::interrupt::install(cli.quiet);
    match dispatch(&cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn load_config(cfg: &ConfigArgs) -> Result<Config> {
    let mut config = match &cfg.config {
        Some(p) => Config::load(p)?,
        None => Config::new(),
    };
    for s in &cfg.set {
        config.set(s)?;
    }
    Ok(config)
}

fn set_voxel_size(config: &mut Config, voxel_size_um: Option<f64>) -> Result<()> {
    if let Some(v) = voxel_size_um {
        if !(v.is_finite() && v > 0.0) {
            bail!("--voxel-size-um must be a positive number of micrometres, got {v}");
        }
        config.set_value("import.voxel_size_um", toml::Value::Float(v))?;
    }
    Ok(())
}

fn workdir(cli: &Cli, default: &str) -> PathBuf {
    cli.workdir
        .clone()
        .unwrap_or_else(|| PathBuf::from(default))
}

fn dispatch(cli: &Cli) -> Result<ExitCode> {
    match &cli.command {
        Command::Import {
            input,
            voxel_size_um,
            cfg,
        } => {
            let mut config = load_config(cfg)?;
            set_voxel_size(&mut config, *voxel_size_um)?;
            let source = file_source(input)?;
            run_chain(
                cli,
                &workdir(cli, "snowpen-run"),
                config,
                source,
                Some("import".into()),
                None,
            )
        }
        Command::Run {
            input,
            voxel_size_um,
            cfg,
            until,
        } => {
            let mut config = load_config(cfg)?;
            set_voxel_size(&mut config, *voxel_size_um)?;
            let source = file_source(input)?;
            run_chain(
                cli,
                &workdir(cli, "snowpen-run"),
                config,
                source,
                until.clone(),
                None,
            )
        }
        Command::Demo { cfg } => {
            let mut config = load_config(cfg)?;
            snowpen::stages::apply_demo_defaults(&mut config)?;
            run_chain(
                cli,
                &workdir(cli, "snowpen-demo"),
                config,
                Source::Synth,
                None,
                None,
            )
        }
        Command::Stage { name, set, force } => {
            let wd = workdir(cli, "snowpen-run");
            let record = RunRecord::load(&wd)?;
            let mut config = Config::from_toml_str(&record.config_toml)?;
            for s in set {
                config.set(s)?;
            }
            let name = match (name.as_str(), &record.source) {
                ("source", Source::File { .. }) => "import".to_string(),
                ("source", Source::Synth) => "synth".to_string(),
                _ => name.clone(),
            };
            let force = force.then(|| name.clone());
            let pipeline = Pipeline::new(config, record.source, &wd)?;
            let summary = pipeline.run(&RunOptions {
                until: Some(name),
                force,
                quiet: cli.quiet,
                ..Default::default()
            })?;
            print_summary(cli, &summary)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Status => {
            let wd = workdir(cli, "snowpen-run");
            let sweeps = snowpen::commands::slurm::array_status(&wd)?;
            let studies = snowpen::commands::slurm::study_array_status(&wd)?;
            // A study's run directory has no run record (no `snowpen run` made it): its arrays
            // are all there is to show.
            let record = if wd.join(snowpen::pipeline::RUN_RECORD).exists() || studies.is_empty() {
                Some(RunRecord::load(&wd)?)
            } else {
                None
            };
            let lines = match &record {
                Some(record) => {
                    let config = Config::from_toml_str(&record.config_toml)?;
                    Pipeline::new(config, record.source.clone(), &wd)?.status()?
                }
                None => Vec::new(),
            };
            if cli.json {
                if sweeps.is_empty() && studies.is_empty() {
                    println!("{}", serde_json::to_string_pretty(&lines)?);
                } else {
                    let mut doc = serde_json::json!({ "stages": lines });
                    if !sweeps.is_empty() {
                        doc["sweep_arrays"] = serde_json::to_value(&sweeps)?;
                    }
                    if !studies.is_empty() {
                        doc["study_arrays"] = serde_json::to_value(&studies)?;
                    }
                    println!("{}", serde_json::to_string_pretty(&doc)?);
                }
            } else {
                match &record {
                    Some(record) => println!(
                        "run directory {} (source: {})",
                        wd.display(),
                        describe(&record.source)
                    ),
                    None => println!("run directory {} (studies only)", wd.display()),
                }
                for l in &lines {
                    let key = l.key.as_deref().unwrap_or("-");
                    if l.fresh {
                        println!("{:<9} {:<17} fresh", l.stage, key);
                    } else {
                        println!("{:<9} {:<17} stale: {}", l.stage, key, l.reasons.join("; "));
                    }
                }
                let missing = snowpen::pipeline::missing_stages();
                if !missing.is_empty() {
                    println!("not available in this build yet: {}", missing.join(", "));
                }
                print!("{}", snowpen::commands::slurm::format_array_status(&sweeps));
                print!(
                    "{}",
                    snowpen::commands::slurm::format_array_status(&studies)
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Sweep {
            set,
            jobs,
            dry_run,
            slurm,
            plan,
            only,
            collect,
        } => {
            use snowpen::commands::slurm as sl;
            if let Some(dir) = plan {
                if slurm.slurm {
                    bail!(
                        "--slurm writes a sweep's jobs; --plan {} runs one of them",
                        dir.display()
                    );
                }
                let p = sl::ArrayPlan::load(dir)?;
                if !set.is_empty() {
                    bail!(
                        "--plan {} carries its own --set lists; give none",
                        dir.display()
                    );
                }
                let wd = cli.workdir.clone().unwrap_or_else(|| p.workdir.clone());
                let config = Config::from_toml_str(&p.record.config_toml)?;
                if let Some(part) = only {
                    let part = snowpen::commands::parse_part(part, p.variants)?;
                    let s = snowpen::commands::sweep_part(
                        &config,
                        &p.record.source,
                        &wd,
                        &p.sets,
                        dir,
                        &part,
                        cli.quiet,
                    )?;
                    if cli.json {
                        println!("{}", serde_json::to_string_pretty(&s)?);
                    }
                    let failed = s
                        .variants
                        .iter()
                        .filter(|(_, st)| *st != snowpen::commands::VariantStatus::Ok)
                        .count();
                    if failed > 0 {
                        eprintln!("error: {failed} of the variants run here failed (see their records in {})", dir.join("tasks").display());
                        return Ok(ExitCode::FAILURE);
                    }
                    return Ok(ExitCode::SUCCESS);
                }
                if !*collect {
                    bail!("--plan needs --only or --collect (to run the whole sweep here, use `snowpen sweep --set …`)");
                }
                let summary = snowpen::commands::sweep_collect(
                    &config,
                    &p.record.source,
                    &wd,
                    &p.sets,
                    dir,
                    cli.quiet,
                )?;
                return report_sweep(cli, &summary);
            }
            let wd = workdir(cli, "snowpen-run");
            let record = RunRecord::load(&wd)?;
            let config = Config::from_toml_str(&record.config_toml)?;
            if slurm.slurm {
                let scripts = sl::write_array(&record, &wd, set, &slurm.options()?, *dry_run)?;
                return slurm.report(cli, &scripts, *dry_run);
            }
            if *dry_run {
                let plan = snowpen::commands::sweep_plan(&config, &record.source, &wd, set)?;
                if cli.json {
                    println!("{}", serde_json::to_string_pretty(&plan)?);
                } else if !cli.quiet {
                    print!("{}", snowpen::commands::format_sweep_plan(&plan));
                }
                return Ok(ExitCode::SUCCESS);
            }
            let opts = snowpen::commands::SweepOptions {
                jobs: *jobs,
                quiet: cli.quiet,
            };
            let summary = snowpen::commands::sweep(&config, &record.source, &wd, set, &opts)?;
            report_sweep(cli, &summary)
        }
        Command::Study {
            file,
            jobs,
            out,
            dry_run,
            only,
            slurm,
        } => {
            let wd = workdir(cli, "snowpen-study");
            if slurm.slurm {
                if only.is_some() || out.is_some() {
                    bail!(
                        "--slurm writes the jobs of the whole study: give neither --only nor --out"
                    );
                }
                let scripts = snowpen::commands::slurm::write_study_array(
                    file,
                    &wd,
                    &slurm.options()?,
                    *dry_run,
                )?;
                return slurm.report(cli, &scripts, *dry_run);
            }
            if only.as_deref().map(str::trim) == Some("shared") {
                let done = snowpen::commands::study_shared(file, &wd, cli.quiet)?;
                if cli.json {
                    println!("{}", serde_json::to_string_pretty(&done)?);
                } else if !cli.quiet {
                    for (real, stages) in &done {
                        let what: Vec<String> = stages
                            .iter()
                            .map(|r| format!("{} {:?}", r.stage, r.action).to_lowercase())
                            .collect();
                        println!(
                            "realisation {real}: {}",
                            if what.is_empty() {
                                "no shared stage".into()
                            } else {
                                what.join(", ")
                            }
                        );
                    }
                }
                return Ok(ExitCode::SUCCESS);
            }
            if let Some(only) = only {
                let opts = snowpen::commands::StudyOptions {
                    jobs: *jobs,
                    quiet: cli.quiet,
                    out: None,
                };
                let lines = snowpen::commands::study_part(file, &wd, only, &opts)?;
                if cli.json {
                    println!("{}", serde_json::to_string_pretty(&lines)?);
                }
                let mut failed = 0;
                for l in &lines {
                    match &l.error {
                        Some(e) => {
                            failed += 1;
                            eprintln!(
                                "error: study run #{} ({} on realisation {}) failed: {e}",
                                l.run, l.setting, l.realisation
                            );
                        }
                        None if !cli.quiet && !cli.json => println!(
                            "run #{} {} on realisation {}: ok (dem {})",
                            l.run,
                            l.setting,
                            l.realisation,
                            if l.dem_reused { "reused" } else { "computed" }
                        ),
                        None => {}
                    }
                }
                return Ok(if failed > 0 {
                    ExitCode::FAILURE
                } else {
                    ExitCode::SUCCESS
                });
            }
            if *dry_run {
                let plan = snowpen::commands::study_plan(file, &wd)?;
                if cli.json {
                    println!("{}", serde_json::to_string_pretty(&plan)?);
                } else if !cli.quiet {
                    print!("{}", snowpen::commands::format_sweep_plan(&plan));
                }
                return Ok(ExitCode::SUCCESS);
            }
            let opts = snowpen::commands::StudyOptions {
                jobs: *jobs,
                quiet: cli.quiet,
                out: out.clone(),
            };
            let s = snowpen::commands::study(file, &wd, &opts)?;
            if cli.json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else if !cli.quiet {
                print!("{}", snowpen::commands::format_study(&s));
            }
            for r in s.runs.iter().filter(|r| r.error.is_some()) {
                eprintln!(
                    "error: study run {} on realisation {} failed: {}",
                    s.settings[r.setting].label,
                    s.realisations[r.realisation].label,
                    r.error.as_deref().unwrap_or_default()
                );
            }
            Ok(if s.failed > 0 {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            })
        }
        Command::Penetrate {
            spheres,
            bonds,
            bond_tolerance_m,
            allow_lost_bonds,
            out,
            cfg,
        } => {
            let config = load_config(cfg)?;
            let wd = workdir(cli, "snowpen-penetrate");
            let summary = snowpen::commands::penetrate(
                &config,
                spheres,
                bonds.as_deref(),
                *bond_tolerance_m,
                *allow_lost_bonds,
                &wd,
                out.as_deref(),
                cli.quiet,
            )?;
            print_summary(cli, &summary)?;
            if let (false, Some(p)) = (cli.json || cli.quiet, summary.stages.first()) {
                let i = &p.info;
                println!(
                    "bonds: {} listed, {} kept, {} lost; {} sphere-pair contacts ({:.2} per bond)",
                    i["bonds_listed"],
                    i["bonds_kept"],
                    i["bonds_lost"],
                    i["bond_contacts"],
                    i["contacts_per_bond"].as_f64().unwrap_or(0.0)
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Smp { files, out, cfg } => {
            let config = load_config(cfg)?;
            let (lines, failures) = snowpen::commands::smp(&config, files, out)?;
            if cli.json {
                println!("{}", serde_json::to_string_pretty(&lines)?);
            } else {
                for l in &lines {
                    let input = l["input"].as_str().unwrap_or("?");
                    if l["ok"] == true {
                        if !cli.quiet {
                            let r = &l["report"];
                            println!(
                                "{input}: {} samples, {:.2} mm, {} shot-noise windows → {}",
                                r["sample_count"],
                                r["length_mm"].as_f64().unwrap_or(f64::NAN),
                                r["shot_noise_windows"],
                                out.join(format!("{}_*", l["name"].as_str().unwrap_or("?")))
                                    .display()
                            );
                        }
                    } else {
                        // The post crate's errors name the file already.
                        let _ = input;
                        eprintln!("error: {}", l["error"].as_str().unwrap_or("?"));
                    }
                }
            }
            Ok(if failures > 0 {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            })
        }
        Command::Config { cfg } => {
            let config = load_config(cfg)?;
            print!("{}", snowpen::stages::full_config_toml(&config)?);
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn report_sweep(cli: &Cli, summary: &snowpen::commands::SweepSummary) -> Result<ExitCode> {
    if cli.json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    } else if !cli.quiet {
        print!("{}", snowpen::commands::format_sweep(summary));
    }
    for r in &summary.rows {
        if let Some(e) = &r.error {
            let name: Vec<String> = r
                .overrides
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            eprintln!(
                "error: sweep variant #{} ({}) failed: {e}",
                r.variant,
                name.join(" ")
            );
        }
    }
    Ok(if summary.failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

fn describe(s: &Source) -> String {
    match s {
        Source::File { path } => path.display().to_string(),
        Source::Synth => "synthetic sample ([synth])".into(),
        Source::Packing(p) => format!("external packing {}", p.spheres.display()),
    }
}

fn file_source(input: &Path) -> Result<Source> {
    if !input.exists() {
        bail!("input {} does not exist", input.display());
    }
    let path = input
        .canonicalize()
        .with_context(|| format!("cannot resolve input path {}", input.display()))?;
    Ok(Source::File { path })
}

fn run_chain(
    cli: &Cli,
    wd: &Path,
    config: Config,
    source: Source,
    until: Option<String>,
    force: Option<String>,
) -> Result<ExitCode> {
    let opts = RunOptions {
        until,
        force,
        quiet: cli.quiet,
        ..Default::default()
    };
    let summary = snowpen::pipeline::run_recorded(config, source, wd, &opts)?;
    print_summary(cli, &summary)?;
    Ok(ExitCode::SUCCESS)
}

fn print_summary(cli: &Cli, summary: &RunSummary) -> Result<()> {
    if cli.json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    } else if !cli.quiet {
        print!("{}", format_summary(summary));
    }
    Ok(())
}
