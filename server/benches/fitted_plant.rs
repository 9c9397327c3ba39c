//! The privileged baseline (nine setpoints × 60 s, 540 s) on the fitted plant
//! (`config/plant-fitted.toml`: servo with dead time, lag, speed limit and 2 ms updates,
//! backlash, parameter mismatch) and, for comparison, on the nominal plant, on a virtual clock.
//!
//! Target (issue 17): one 540 s run on the fitted plant under 2 s on this machine.
//!
//! Run: `cargo bench -p softbci-server --bench fitted_plant` (about 1 min on 2 cores).

use std::time::Duration;

use clap::Parser;
use criterion::{Criterion, criterion_group, criterion_main};
use softbci_core::offline::runner;
use softbci_server::experiment::{self, ExperimentArgs};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: ExperimentArgs,
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("closed loop");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(30));
    for (name, extra) in [
        ("540 s privileged, nominal plant", &[][..]),
        ("540 s privileged, fitted plant", &["--plant", "fitted"][..]),
        (
            "540 s privileged, fitted plant, integral action",
            &[
                "--plant",
                "fitted",
                "--integral-gain",
                "1",
                "--integral-max-mm",
                "40",
            ][..],
        ),
    ] {
        let argv = ["experiment", "privileged"].iter().chain(extra).copied();
        let template = match Cli::try_parse_from(argv)
            .map_err(anyhow::Error::from)
            .and_then(|c| experiment::build(&c.args))
        {
            Ok((t, _)) => t,
            Err(e) => {
                eprintln!("cannot set up {name}: {e:#}");
                return;
            }
        };
        g.bench_function(name, |b| {
            b.iter(|| runner::run(&template, &mut |_| {}).map(|r| r.axis_switches))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
