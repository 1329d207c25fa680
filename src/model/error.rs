//! The model layer's one error type, [`Error`]: a parameter set that does not read or validate.
//! Each kind names the key and what is allowed, so every one is the user's to fix (status 2).

pub use super::params::{ParamError, ParamsError};

/// Every error the model layer returns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Params(#[from] ParamsError),
    #[error(transparent)]
    Param(#[from] ParamError),
}

impl Error {
    /// The process exit status this error asks for: 2, the input is the user's to fix.
    pub fn exit_code(&self) -> i32 {
        2
    }

    /// The status `cause` asks for if it is this layer's error or one of its kinds; `None` for
    /// an error of another layer. The layers above ask this one for what they do not know, so
    /// the CLI asks only the top (`cli::exit_code`).
    pub fn exit_code_of(cause: &(dyn std::error::Error + 'static)) -> Option<i32> {
        if let Some(e) = cause.downcast_ref::<Error>() {
            return Some(e.exit_code());
        }
        (cause.is::<ParamsError>() || cause.is::<ParamError>()).then_some(2)
    }
}
