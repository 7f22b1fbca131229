//! `moirl robot …`: model generators.

use super::CliResult;
use clap::{Args, Subcommand, ValueEnum};
use moirl::dynamics::human_arm::{human_arm_urdf, ArmAnthropometrics, Sex};

/// The `moirl robot` subcommands.
#[derive(Subcommand, Debug)]
pub enum RobotCommand {
    /// A planar shoulder–elbow human arm URDF from anthropometrics (Dumas et al. 2007), on stdout.
    HumanArm(HumanArmArgs),
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum SexArg {
    Male,
    Female,
}

/// Arguments of `moirl robot human-arm`.
#[derive(Args, Debug)]
pub struct HumanArmArgs {
    /// Sex of the subject (selects the Dumas 2007 table).
    #[arg(long, value_enum)]
    sex: SexArg,
    /// Body mass (kg).
    #[arg(long)]
    mass: f64,
    /// Upper-arm length, shoulder → elbow (m).
    #[arg(long)]
    upper_arm: f64,
    /// Forearm length, elbow → wrist (m).
    #[arg(long)]
    forearm: f64,
    /// Hand length, wrist → tip of the third finger (m).
    #[arg(long)]
    hand: f64,
}

/// Runs `moirl robot …`.
pub fn run(cmd: RobotCommand) -> CliResult {
    match cmd {
        RobotCommand::HumanArm(a) => {
            let anthropometrics = ArmAnthropometrics {
                sex: match a.sex {
                    SexArg::Male => Sex::Male,
                    SexArg::Female => Sex::Female,
                },
                body_mass: a.mass,
                upper_arm: a.upper_arm,
                forearm: a.forearm,
                hand: a.hand,
            };
            let urdf = human_arm_urdf(&anthropometrics)?;
            print!("{urdf}");
            Ok(())
        }
    }
}
