//! The learned planners' rows of the registry (feature `learned`): the six methods of the
//! SoftCTRL paper from their checkpoints, and `torchscript:PATH`.

use std::path::PathBuf;
use std::sync::Arc;

use learned::Method;

use crate::{Entry, Group, Settings, SettingsError, TORCHSCRIPT_PREFIX};

/// What each method is, in one line.
fn description(m: Method) -> &'static str {
    match m {
        Method::BcPerturb => "behaviour cloning on perturbed logs (the paper's BC-perturb)",
        Method::Bptt => "BC-perturb fine-tuned through the differentiable closed loop",
        Method::Ppo => "PPO from BC-perturb",
        Method::Sac => "SAC from BC-perturb",
        Method::SacExkl => "SAC with an explicit KL term to BC-perturb",
        Method::SacImkl => "SAC with the implicit entropy-KL control (SoftCTRL)",
    }
}

/// The rows, checked against `settings` (a known profile and device).
pub(crate) fn entries(settings: &Settings) -> Result<Vec<Entry>, SettingsError> {
    learned::Profile::named(&settings.profile).map_err(|e| SettingsError::Profile(e.to_string()))?;
    let device = learned::parse_device(&settings.device).map_err(|e| SettingsError::Device(e.to_string()))?;
    let mut rows = Vec::new();
    for m in learned::METHODS {
        let (models, profile) = (settings.models.clone(), settings.profile.clone());
        rows.push(Entry {
            name: m.name().into(),
            description: description(m).into(),
            group: Group::Learned,
            prefix: false,
            factory: Arc::new(move |_| {
                Ok(Box::new(learned::LearnedPlanner::new(m, models.clone(), profile.clone(), device)))
            }),
        });
    }
    rows.push(Entry {
        name: TORCHSCRIPT_PREFIX.into(),
        description: "a TorchScript module over the vectorized observation (`bench export`)".into(),
        group: Group::Other,
        prefix: true,
        factory: Arc::new(move |name| {
            let path = PathBuf::from(&name[TORCHSCRIPT_PREFIX.len()..]);
            Ok(Box::new(learned::TorchScriptPlanner::load(name, path, device)?))
        }),
    });
    Ok(rows)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_names_without_the_feature_are_the_learned_crates() {
        assert_eq!(crate::LEARNED.to_vec(), learned::METHODS.map(|m| m.name()).to_vec());
        assert_eq!(crate::TORCHSCRIPT_PREFIX, learned::torchscript::PREFIX);
    }
}
