//! Shoal's integration tests, in one harness (one binary to build and link; the tests of
//! every module share its threads): each module is one subject, and each test starts the real
//! `shoal` executable. Tests that run fleets of processes, realtime runs or work on every core
//! take `shoal_tests::heavy()`, so that no two of them share the machine: on two cores a
//! realtime run's timing figures would meet another's load.

mod bench;
mod docs;
mod faults;
mod hostile;
mod hosts;
mod in_process;
mod laws;
mod link;
mod mcap;
mod models;
mod multi_process;
mod onboard;
mod placement;
mod plots;
mod replay;
mod report;
mod resources;
mod safety;
mod scale;
mod sea;
mod soak;
mod sweep;
mod tidy;
mod torpedo;
mod users;
