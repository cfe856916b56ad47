//! The activation a conv applies after its bias, in its epilogue.

/// Activation applied after a conv's bias.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    /// None.
    Identity,
    /// max(x, 0).
    Relu,
}
