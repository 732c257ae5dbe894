//! CDR (de)serialisation of messages as rosbag2 stores them: a 4-byte encapsulation header, then the
//! CDR body (little endian on every platform ROS 2 runs on; big endian is read too).

use anyhow::Context as _;
use rsu_bag::{CdrEndianness, cdr_payload};

/// CDR little-endian encapsulation header.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Serialises a message with the little-endian encapsulation header.
pub fn to_cdr<T: serde::Serialize>(msg: &T) -> anyhow::Result<Vec<u8>> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)
        .context("CDR-serialising a message")?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE_HEADER);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Deserialises a message stored with its encapsulation header.
pub fn from_cdr<T: serde::de::DeserializeOwned>(data: &[u8]) -> anyhow::Result<T> {
    let (endianness, body) = cdr_payload(data)?;
    let (msg, _) = match endianness {
        CdrEndianness::Little => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        CdrEndianness::Big => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
    }
    .with_context(|| format!("CDR-deserialising a message of {} bytes", data.len()))?;
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rsu_msgs::std_msgs::Header;

    #[test]
    fn round_trips_and_rejects_truncated_bytes() {
        let h = Header {
            stamp: rsu_msgs::builtin_interfaces::Time { sec: 5, nanosec: 7 },
            frame_id: "lidar_a".into(),
        };
        let bytes = to_cdr(&h).unwrap();
        assert_eq!(&bytes[..4], &CDR_LE_HEADER);
        let back: Header = from_cdr(&bytes).unwrap();
        assert_eq!(back, h);
        assert!(from_cdr::<Header>(&bytes[..bytes.len() - 3]).is_err());
        assert!(from_cdr::<Header>(&bytes[..2]).is_err());
    }
}
