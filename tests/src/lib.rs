//! Helpers shared by the integration tests: locating eval data, starting the server, running node scripts.
