//! Single-view geometry for photos without depth (issue 15): straight line segments
//! ([`lines`]) and from them the camera's focal length, gravity and horizon ([`vanishing`]).
//! Depends on `geom` only, so the page (wasm) runs the same code as the server.

pub mod lines;
pub mod vanishing;
