//! Times `sdt::report::write` on a cache that already holds a pipeline's artifacts:
//!
//! ```text
//! cargo run --release --example report -- PIPELINE.toml CACHE OUT [REPEATS]
//! ```
//! (`-` for PIPELINE: the embedded quick pipeline). Prints the wall time of each report, its
//! size, its figures and its headline numbers.

use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [pipeline, cache, out, rest @ ..] = args.as_slice() else {
        return Err("usage: report PIPELINE.toml|- CACHE OUT [REPEATS]".into());
    };
    let repeats: usize = rest.first().map_or(Ok(1), |r| r.parse())?;
    let spec = if pipeline == "-" {
        sdt::pipelines::quick()
    } else {
        let text = std::fs::read_to_string(pipeline)?;
        sdt::PipelineSpec::parse(sdt::spec::Source::new(pipeline.as_str(), text), "report")
            .map_err(|e| e.render())?
    };
    let plan = sdt::Plan::build(spec, &sdt::registry::standard()).map_err(|e| e.render())?;
    let cache = sdt::cache::Cache::open(&PathBuf::from(cache))?;
    for _ in 0..repeats {
        let t = Instant::now();
        let s = sdt::report::write(&plan, &cache, out.as_ref(), &Default::default())?;
        println!(
            "{:.3} s  {} files, {} bytes, {} figures, {} nodes not cached, sections {:?}",
            t.elapsed().as_secs_f64(),
            s.files,
            s.bytes,
            s.figures,
            s.missing,
            s.sections
        );
        for w in &s.warnings {
            println!("  warning: {w}");
        }
    }
    let h = sdt::report::headlines(&plan, &cache)?;
    for h in h {
        println!("  {}: {} ({})", h.label, h.value, h.detail);
    }
    Ok(())
}
