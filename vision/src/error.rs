//! Errors of this crate.

/// Everything that can go wrong in this crate. A failed localization is one of these, never a
/// zero vector.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum VisionError {
    /// No pixel of the image shows the object.
    #[error("{what} is not visible: no pixel of the {width}x{height} image shows it")]
    NotVisible {
        what: String,
        width: usize,
        height: usize,
    },
    /// The object's pixels reach the image border or pixels without a measurement (what an
    /// image shift uncovers), so part of it may be outside the image.
    #[error(
        "{what} is cut by the image border: {cut} of its {pixels} pixels touch the border or \
         uncovered pixels"
    )]
    CutByBorder {
        what: String,
        cut: usize,
        pixels: usize,
    },
    /// Too few of the object's pixels carry usable depth (not missing, nearer than the far
    /// plane) to fit it.
    #[error(
        "{what}: only {with_depth} of its {pixels} pixels have depth (not missing, nearer than \
         the far plane at {far} m); need at least {needed}"
    )]
    NoDepth {
        what: String,
        with_depth: usize,
        pixels: usize,
        far: f64,
        needed: usize,
    },
    /// The frame does not have the camera's image size.
    #[error("a {found_w}x{found_h} frame for a camera of {width}x{height}")]
    FrameSize {
        width: usize,
        height: usize,
        found_w: usize,
        found_h: usize,
    },
    /// An argument out of its range.
    #[error("{name}: {reason}")]
    InvalidArgument { name: String, reason: String },
}

/// This crate's result type.
pub type Result<T> = std::result::Result<T, VisionError>;
