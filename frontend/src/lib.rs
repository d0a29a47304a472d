//! ZeroScene browser app.
