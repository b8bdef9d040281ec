//! The plug-in list of `robot-sim run`: contact models, per-cycle hooks and background workers.
//! Each part of the simulated cell adds itself here with ONE line (keep them one line each).

use super::contact::{Intruder, TablePlane};
use super::world::Hooks;

/// What plug-ins may look at while they install themselves.
pub struct PluginContext<'a> {
    /// The configuration.
    pub config: &'a rt_config::Config,
    /// `--scenario`, if given.
    pub scenario: Option<&'a std::path::Path>,
    /// `--layout-seed`: the scenario's objects at poses drawn from this seed.
    pub layout_seed: Option<u64>,
}

/// Installs every plug-in.
pub fn install(ctx: &PluginContext<'_>, hooks: &mut Hooks) -> anyhow::Result<()> {
    hooks.add_contact(TablePlane::from_config(ctx.config));
    Intruder::from_config(ctx.config)
        .into_iter()
        .for_each(|i| hooks.add_contact(i));
    hooks.add_worker("sim-frame", crate::render::publish::worker);
    crate::cell::install(ctx, hooks)?;
    Ok(())
}
