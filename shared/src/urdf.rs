//! URDF loader (filled in by the model issue).
