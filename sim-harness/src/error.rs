//! Typed errors of the simulator. Every message says what was wrong and what to do.
use std::path::PathBuf;

/// Everything that can go wrong when configuring or running the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A task name that is none of TR, TC, TE.
    #[error(
        "unknown task `{0}`: use one of TR (target reaching), TC (circling), TE (escape), or TE-late (escape, later reward)"
    )]
    UnknownTask(String),
    /// A teacher/policy name that does not exist.
    #[error("unknown policy `{0}`: use one of oracle, random, walker")]
    UnknownPolicy(String),
    /// A configuration value outside its allowed range.
    #[error("configuration value `{name}` = {value} is out of range: {expected}")]
    OutOfRange {
        /// Name of the field.
        name: &'static str,
        /// The offending value, formatted.
        value: String,
        /// What would be accepted.
        expected: &'static str,
    },
    /// The asset directory cannot be read or misses a file.
    #[error("cannot read asset `{}`: {reason}. Point --assets at a folder holding robotics-rl-srl's back_ground.jpg, robot_margin3_pixel_only_tag.png, red_square.png, blue_square.png and yellow_T.jpg (e.g. ../shared/discorl)", path.display())]
    Asset {
        /// The file that failed.
        path: PathBuf,
        /// Why it failed.
        reason: String,
    },
    /// An image with the wrong dimensions.
    #[error("image `{what}` is {got_w}x{got_h}, expected {expected}")]
    ImageSize {
        /// Which image.
        what: String,
        /// Actual width.
        got_w: u32,
        /// Actual height.
        got_h: u32,
        /// Expected dimensions, in words.
        expected: String,
    },
    /// An action index outside 0..4.
    #[error("action {0} is not one of the 4 discrete actions (0=+x, 1=-x, 2=+y, 3=-y)")]
    BadAction(i64),
    /// The episode is over; call `reset` first.
    #[error("episode already finished after {0} steps: call reset() before stepping again")]
    EpisodeOver(u32),
    /// File-system trouble while writing a dataset or plot.
    #[error("I/O error on `{}`: {source}", path.display())]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A dataset that cannot be merged or read.
    #[error("dataset `{}`: {reason}", path.display())]
    Dataset {
        /// Dataset folder.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Plotting failed.
    #[error("plot `{}` failed: {reason}", path.display())]
    Plot {
        /// Output file.
        path: PathBuf,
        /// Backend message.
        reason: String,
    },
}

impl SimError {
    /// Shorthand for an out-of-range error.
    pub fn range(
        name: &'static str,
        value: impl std::fmt::Display,
        expected: &'static str,
    ) -> Self {
        SimError::OutOfRange {
            name,
            value: value.to_string(),
            expected,
        }
    }

    /// Shorthand for an I/O error on a path.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SimError::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result alias of the simulator.
pub type SimResult<T> = Result<T, SimError>;
