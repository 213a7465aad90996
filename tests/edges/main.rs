//! The edges' tests in one binary: the command line, the Zenoh service, the ROS 2 node (with a
//! Cyclone DDS peer), the 3D pages in headless Chromium, the live page's web server under attack, and
//! hostile input to the binary.

#[path = "../common/mod.rs"]
mod common;

mod cli;
mod fleet;
mod hostile;
mod ros2;
mod service;
mod task_view;
mod trust;
mod versions;
mod view;
mod web;
