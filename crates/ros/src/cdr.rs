//! CDR (OMG Common Data Representation, version 1, as ROS 2's `rmw` layers and `rosbag2` use
//! it) with the 4-byte encapsulation header.
//!
//! A payload is `[0x00, id, 0x00, 0x00]` followed by the message, where `id` is 0x01 for
//! little-endian (`CDR_LE`, what vservo writes) or 0x00 for big-endian (`CDR_BE`, accepted on
//! read). Alignment counts from the first byte after the header. The last two header bytes are
//! the options; DDS implementations may put the count of trailing padding bytes there, so up to
//! 3 bytes after the message are accepted. The encoding itself is `cdr-encoding` (the codec of
//! RustDDS).

use crate::error::{Error, Result};
use crate::msg::Message;
use byteorder::{BigEndian, LittleEndian};

/// The header vservo writes: CDR, little-endian, no options.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Encodes `msg` as a CDR payload with the little-endian encapsulation header.
pub fn encode<M: Message>(msg: &M) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<M, LittleEndian, _>(&mut out, msg).map_err(|e| Error::Cdr {
        type_name: M::DEF.type_name(),
        action: "encoding",
        reason: e.to_string(),
    })?;
    Ok(out)
}

/// Decodes a CDR payload (with its encapsulation header) as `M`.
pub fn decode<M: Message>(payload: &[u8]) -> Result<M> {
    let Some((header, body)) = payload.split_first_chunk::<4>() else {
        return Err(Error::Encapsulation {
            type_name: M::DEF.type_name(),
            header: payload.to_vec(),
        });
    };
    let decoded = match (header[0], header[1]) {
        (0x00, 0x01) => cdr_encoding::from_bytes::<M, LittleEndian>(body),
        (0x00, 0x00) => cdr_encoding::from_bytes::<M, BigEndian>(body),
        _ => {
            return Err(Error::Encapsulation {
                type_name: M::DEF.type_name(),
                header: header.to_vec(),
            });
        }
    };
    let (msg, used) = decoded.map_err(|e| Error::Cdr {
        type_name: M::DEF.type_name(),
        action: "decoding",
        reason: e.to_string(),
    })?;
    let left = body.len().saturating_sub(used);
    if left > 3 {
        return Err(Error::TrailingBytes {
            type_name: M::DEF.type_name(),
            count: left,
            len: payload.len(),
        });
    }
    Ok(msg)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::msg::builtin_interfaces::Time;
    use crate::msg::sensor_msgs::Image;
    use crate::msg::std_msgs::Header;

    fn image() -> Image {
        Image {
            header: Header::new(Time { sec: 1, nanosec: 2 }, "cam"),
            height: 2,
            width: 3,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 9,
            data: (0..18).collect(),
        }
    }

    #[test]
    fn round_trip_and_header() {
        let bytes = encode(&image()).unwrap();
        assert_eq!(bytes[..4], CDR_LE_HEADER);
        // sec, nanosec, then the frame id "cam\0" with its length 4.
        assert_eq!(bytes[4..16], [1, 0, 0, 0, 2, 0, 0, 0, 4, 0, 0, 0]);
        assert_eq!(decode::<Image>(&bytes).unwrap(), image());
    }

    #[test]
    fn malformed_payloads_are_errors_not_panics() {
        let bytes = encode(&image()).unwrap();
        for n in 0..bytes.len() {
            assert!(decode::<Image>(&bytes[..n]).is_err(), "prefix of {n} bytes");
        }
        let mut xcdr2 = bytes.clone();
        xcdr2[1] = 0x07;
        assert!(matches!(
            decode::<Image>(&xcdr2),
            Err(Error::Encapsulation { .. })
        ));
        let mut long = bytes.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(matches!(
            decode::<Image>(&long),
            Err(Error::TrailingBytes { count: 8, .. })
        ));
        // A data length far beyond the payload.
        let mut huge = bytes;
        let at = huge.len() - 18 - 4;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<Image>(&huge).is_err());
    }
}
