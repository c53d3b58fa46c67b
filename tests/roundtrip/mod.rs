//! Round trips of every message type through our ROS 2 MCAP writer, the `mcap` crate's reader and
//! `decode_message` / `decode_generic`; writer atomicity, determinism, metadata and copy-and-add.
//! Split as `samples` (the messages and read-back helpers), `messages` (per type) and `writer`.

mod messages;
mod samples;
mod writer;
