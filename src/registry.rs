//! Every stage kind sdt knows, registered explicitly in one place.

use sdt_engine::Registry;

use crate::stages;

/// The standard kinds (the engine's built-in `sweep` and every sdt stage kind), plus the
/// engine's test kinds when [`sdt_engine::testing::TEST_KINDS_ENV`] is `1`.
pub fn standard() -> Registry {
    let mut r = Registry::new();
    r.register(stages::simulate::Simulate);
    r.register(stages::lift::Lift);
    r.register(stages::perturb::Perturb);
    r.register(stages::project::Project);
    r.register(stages::split::Split);
    r.register(stages::import::Import);
    r.register(stages::truth::Truth);
    r.register(stages::baseline::Baselines);
    stages::field::register(&mut r);
    r.register(stages::infer::Infer);
    sdt_engine::testing::register_from_env(&mut r);
    r
}
