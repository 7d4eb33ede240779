//! `sdt kinds [KIND]`: the registry's kinds, or one described ([`crate::kinds::describe`]).

use crate::kinds::describe;
use crate::stage::Arity;
use crate::{Error, Registry};

/// `sdt kinds`.
pub(super) fn kinds(kind: Option<&str>, registry: &Registry) -> Result<i32, Error> {
    let Some(name) = kind else {
        for k in registry.iter() {
            println!("{:<12} v{:<3} {}", k.kind(), k.version(), k.summary());
        }
        return Ok(0);
    };
    let d = describe(registry, name)?;
    let k = &d.stage;
    println!(
        "{} (version {}, schema {}{})",
        k.kind(),
        k.version(),
        k.schema(),
        if k.seeded() { ", seeded" } else { "" }
    );
    println!("  {}", k.summary());
    for s in k.inputs() {
        let form = if s.arity == Arity::Many {
            "\"STAGE[*]\""
        } else {
            "\"STAGE\""
        };
        println!(
            "  input  {} = {form}{}  {}",
            s.name,
            if s.required { "" } else { " (optional)" },
            s.doc
        );
    }
    for o in k.outputs() {
        println!("  output {o}");
    }
    match &d.defaults {
        Ok(defaults) => println!(
            "  defaults {}",
            serde_json::to_string_pretty(defaults).expect("json")
        ),
        Err(e) => println!("  (has required parameters: {e})"),
    }
    Ok(0)
}
