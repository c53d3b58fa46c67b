//! The MCAP opener on arbitrary bytes (after the magic, so the fuzzer does not spend its time finding it),
//! in both recovery and strict mode, through the summary and the linear path, then every indexed message
//! read and decoded, every attachment read and the damage report (with what reading found) rendered.
#![no_main]

use libfuzzer_sys::fuzz_target;
use recording::file::{OpenOptions, Recording};
use recording::msgs::decode::decode_message;

fuzz_target!(|input: &[u8]| {
    let Some((&mode, rest)) = input.split_first() else { return };
    let mut bytes = recording::file::MAGIC.to_vec();
    bytes.extend_from_slice(rest);
    let options = OpenOptions { strict: mode & 1 == 1, force_linear_scan: mode & 2 == 2 };
    let Ok(recording) = Recording::from_bytes(bytes, options) else { return };
    for message in recording.all_messages().iter().take(64) {
        let Ok(raw) = recording.read(message) else { continue };
        let channel = raw.channel;
        let (schema_name, schema_encoding, schema_data) = match &channel.schema {
            Some(schema) => (schema.name.as_str(), schema.encoding.as_str(), &schema.data[..]),
            None => ("", "", &[][..]),
        };
        let _ =
            decode_message(schema_name, schema_encoding, schema_data, &channel.message_encoding, &raw.data);
    }
    for attachment in recording.attachments().iter().take(16) {
        let _ = recording.attachment_data(attachment);
    }
    for damage in recording.report().damage {
        let _ = damage.to_string();
    }
});
