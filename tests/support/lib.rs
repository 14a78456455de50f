//! Helpers for workspace-level integration tests.
