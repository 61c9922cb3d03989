//! `--randomize [--procedural-mix P]`, shared by `omnidrive sim dataset` and
//! `omnidrive pipeline`, resolved into the one [`Randomization`] every recorder uses.
use anyhow::{Result, bail};
use clap::Args;
use omnidrive_sim::randomize::Randomization;

#[derive(Args, Debug, Clone)]
pub struct RandomizeArgs {
    /// Domain randomisation of the frames (omnidrive_sim::randomize::Randomization::STANDARD:
    /// with --assets, a share of procedural-look episodes; luminosity, exposure, white
    /// balance, camera pose, blur, sensor noise, JPEG, distractors). Draws:
    /// randomization.json.
    #[arg(long)]
    pub randomize: bool,
    /// With --randomize and --assets: the probability that an episode is rendered in the
    /// procedural look instead of the original one (STANDARD: 0.25). Raise it when the
    /// student must also hold in the procedural look.
    #[arg(long, value_name = "P")]
    pub procedural_mix: Option<f64>,
}

impl RandomizeArgs {
    /// The randomisation to record with, or `None` without `--randomize`.
    pub fn resolve(&self) -> Result<Option<Randomization>> {
        match (self.randomize, self.procedural_mix) {
            (false, None) => Ok(None),
            (false, Some(_)) => bail!("--procedural-mix only applies with --randomize; add --randomize or drop --procedural-mix"),
            (true, mix) => {
                let r = Randomization { procedural_mix: mix.unwrap_or(Randomization::STANDARD.procedural_mix), ..Randomization::STANDARD };
                if let Err(e) = r.validate() {
                    bail!("--procedural-mix: {e}");
                }
                Ok(Some(r))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(randomize: bool, procedural_mix: Option<f64>) -> RandomizeArgs {
        RandomizeArgs { randomize, procedural_mix }
    }

    #[test]
    fn standard_unless_the_mix_is_given() {
        assert_eq!(args(false, None).resolve().unwrap(), None);
        assert_eq!(args(true, None).resolve().unwrap(), Some(Randomization::STANDARD));
        let r = args(true, Some(0.5)).resolve().unwrap().unwrap();
        assert_eq!(r.procedural_mix, 0.5);
        assert_eq!(Randomization { procedural_mix: 0.25, ..r }, Randomization::STANDARD);
    }

    #[test]
    fn a_mix_without_randomize_or_out_of_range_is_refused() {
        let e = args(false, Some(0.5)).resolve().unwrap_err().to_string();
        assert!(e.contains("--randomize"), "{e}");
        for bad in [1.5, -0.1, f64::NAN] {
            let e = args(true, Some(bad)).resolve().unwrap_err().to_string();
            assert!(e.contains("procedural_mix"), "{bad}: {e}");
        }
    }
}
