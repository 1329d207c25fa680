//! The control layer's one error type, [`Error`]: a control law, a controller, a schedule or a
//! scenario file that does not validate, curve points a law cannot be fitted through, a
//! scenario's output directory refused, a figure or page that failed ([`Error::Failure`]) and,
//! through `#[from]`, the study layer's (and so every layer's below).

pub use super::controller::ControllerError;
pub use super::law::LawError;
pub use super::pchip::PchipError;
pub use super::regression::RegressionError;
pub use super::scenario::{OutDirError, ScenarioError};
pub use super::schedule::ScheduleError;

/// Every error the control layer returns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error(transparent)]
    OutDir(#[from] OutDirError),
    #[error(transparent)]
    Law(#[from] LawError),
    #[error(transparent)]
    Controller(#[from] ControllerError),
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    #[error(transparent)]
    Pchip(#[from] PchipError),
    #[error(transparent)]
    Regression(#[from] RegressionError),
    #[error(transparent)]
    Study(#[from] crate::study::Error),
    /// A failure that is not the user's to fix (a figure or page that could not be written).
    #[error(transparent)]
    Failure(#[from] anyhow::Error),
}

impl Error {
    /// The process exit status this error asks for: 2 for every kind of this layer (each names
    /// the key or the data at fault), the study layer's own status, 1 for a failure.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Study(e) => e.exit_code(),
            Error::Failure(_) => 1,
            _ => 2,
        }
    }

    /// The status `cause` asks for if it is this layer's error, one of its kinds or a layer's
    /// below; `None` for an error of a layer above or beside (optimize).
    pub fn exit_code_of(cause: &(dyn std::error::Error + 'static)) -> Option<i32> {
        if let Some(e) = cause.downcast_ref::<Error>() {
            return Some(e.exit_code());
        }
        let own = cause.is::<ScenarioError>()
            || cause.is::<OutDirError>()
            || cause.is::<LawError>()
            || cause.is::<ControllerError>()
            || cause.is::<ScheduleError>()
            || cause.is::<PchipError>()
            || cause.is::<RegressionError>();
        if own {
            return Some(2);
        }
        crate::study::Error::exit_code_of(cause)
    }
}
