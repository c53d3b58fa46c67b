//! Shared helpers of the integration tests: open the committed fixtures.
