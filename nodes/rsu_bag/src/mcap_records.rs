//! Bounded parsing of the MCAP record bodies this crate reads (schema, channel, chunk index,
//! statistics). Every length prefix is checked against the bytes of the record before anything is
//! allocated: mcap's own parsers (binrw) reserve a string's declared length up front, so a flipped
//! bit in a 4-byte length asks for up to 4 GiB.

use std::collections::BTreeMap;

/// Reads little-endian fields from a record body, never past its end.
pub(crate) struct Fields<'a> {
    bytes: &'a [u8],
    at: usize,
    what: &'static str,
}

impl<'a> Fields<'a> {
    pub(crate) fn new(bytes: &'a [u8], what: &'static str) -> Self {
        Self { bytes, at: 0, what }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let Some(end) = end else {
            return Err(format!(
                "{}: a field of {n} bytes at offset {} runs past the {}-byte record",
                self.what,
                self.at,
                self.bytes.len()
            ));
        };
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let b = self.take(N)?;
        b.try_into()
            .map_err(|_| format!("{}: field of {N} bytes", self.what))
    }

    pub(crate) fn u16(&mut self) -> Result<u16, String> {
        self.array().map(u16::from_le_bytes)
    }

    pub(crate) fn u32(&mut self) -> Result<u32, String> {
        self.array().map(u32::from_le_bytes)
    }

    pub(crate) fn u64(&mut self) -> Result<u64, String> {
        self.array().map(u64::from_le_bytes)
    }

    /// A `u32` byte length, then that many bytes (checked against what is left).
    pub(crate) fn prefixed(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()?;
        self.take(usize::try_from(n).unwrap_or(usize::MAX))
    }

    pub(crate) fn string(&mut self) -> Result<String, String> {
        let what = self.what;
        let b = self.prefixed()?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what}: a string is not UTF-8"))
    }

    /// A `u32`-byte-length-prefixed map or array, as its own field reader.
    pub(crate) fn nested(&mut self) -> Result<Fields<'a>, String> {
        let what = self.what;
        self.prefixed().map(|b| Fields::new(b, what))
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.at >= self.bytes.len()
    }
}

/// A schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SchemaRecord {
    pub(crate) id: u16,
    pub(crate) name: String,
    pub(crate) encoding: String,
    pub(crate) data: Vec<u8>,
}

impl SchemaRecord {
    pub(crate) fn parse(body: &[u8]) -> Result<Self, String> {
        let mut f = Fields::new(body, "schema record");
        Ok(Self {
            id: f.u16()?,
            name: f.string()?,
            encoding: f.string()?,
            data: f.prefixed()?.to_vec(),
        })
    }
}

/// A channel record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChannelRecord {
    pub(crate) id: u16,
    pub(crate) schema_id: u16,
    pub(crate) topic: String,
    pub(crate) message_encoding: String,
    pub(crate) metadata: BTreeMap<String, String>,
}

impl ChannelRecord {
    pub(crate) fn parse(body: &[u8]) -> Result<Self, String> {
        let mut f = Fields::new(body, "channel record");
        let id = f.u16()?;
        let schema_id = f.u16()?;
        let topic = f.string()?;
        let message_encoding = f.string()?;
        let mut map = f.nested()?;
        let mut metadata = BTreeMap::new();
        while !map.is_empty() {
            let key = map.string()?;
            let value = map.string()?;
            metadata.insert(key, value);
        }
        Ok(Self {
            id,
            schema_id,
            topic,
            message_encoding,
            metadata,
        })
    }
}

/// A chunk index record (summary section).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChunkIndex {
    pub(crate) message_start_time: u64,
    pub(crate) message_end_time: u64,
    pub(crate) chunk_start_offset: u64,
    pub(crate) chunk_length: u64,
    pub(crate) message_index_offsets: BTreeMap<u16, u64>,
    pub(crate) message_index_length: u64,
    pub(crate) compression: String,
    pub(crate) compressed_size: u64,
    pub(crate) uncompressed_size: u64,
}

impl ChunkIndex {
    pub(crate) fn parse(body: &[u8]) -> Result<Self, String> {
        let mut f = Fields::new(body, "chunk index record");
        let message_start_time = f.u64()?;
        let message_end_time = f.u64()?;
        let chunk_start_offset = f.u64()?;
        let chunk_length = f.u64()?;
        let mut map = f.nested()?;
        let mut message_index_offsets = BTreeMap::new();
        while !map.is_empty() {
            let channel_id = map.u16()?;
            let offset = map.u64()?;
            message_index_offsets.insert(channel_id, offset);
        }
        Ok(Self {
            message_start_time,
            message_end_time,
            chunk_start_offset,
            chunk_length,
            message_index_offsets,
            message_index_length: f.u64()?,
            compression: f.string()?,
            compressed_size: f.u64()?,
            uncompressed_size: f.u64()?,
        })
    }
}

/// The parts of a statistics record this crate uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Statistics {
    pub(crate) message_count: u64,
    pub(crate) chunk_count: u32,
    pub(crate) channel_message_counts: BTreeMap<u16, u64>,
}

impl Statistics {
    pub(crate) fn parse(body: &[u8]) -> Result<Self, String> {
        let mut f = Fields::new(body, "statistics record");
        let message_count = f.u64()?;
        let _schema_count = f.u16()?;
        let _channel_count = f.u32()?;
        let _attachment_count = f.u32()?;
        let _metadata_count = f.u32()?;
        let chunk_count = f.u32()?;
        let _message_start_time = f.u64()?;
        let _message_end_time = f.u64()?;
        let mut map = f.nested()?;
        let mut channel_message_counts = BTreeMap::new();
        while !map.is_empty() {
            let channel_id = map.u16()?;
            let count = map.u64()?;
            channel_message_counts.insert(channel_id, count);
        }
        Ok(Self {
            message_count,
            chunk_count,
            channel_message_counts,
        })
    }
}

/// What the summary section says about a file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct SummaryIndex {
    pub(crate) schemas: BTreeMap<u16, SchemaRecord>,
    pub(crate) channels: BTreeMap<u16, ChannelRecord>,
    pub(crate) chunk_indexes: Vec<ChunkIndex>,
    pub(crate) stats: Option<Statistics>,
}

impl SummaryIndex {
    /// The ROS type name of a channel (its schema's name), empty without a schema.
    pub(crate) fn type_name(&self, channel: &ChannelRecord) -> String {
        self.schemas
            .get(&channel.schema_id)
            .map(|s| s.name.clone())
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_string_length_is_an_error_not_an_allocation() {
        // Schema id 1, then a name claiming 0xf0000000 bytes.
        let body = [1, 0, 0, 0, 0, 0xf0, b'a'];
        let err = SchemaRecord::parse(&body).expect_err("runs past the record");
        assert!(err.contains("runs past"), "{err}");
    }

    #[test]
    fn channel_record_parses_with_metadata() {
        let mut body = vec![3, 0, 1, 0];
        for s in ["/a", "cdr"] {
            body.extend_from_slice(&(s.len() as u32).to_le_bytes());
            body.extend_from_slice(s.as_bytes());
        }
        let mut map = Vec::new();
        for s in ["k", "v"] {
            map.extend_from_slice(&(s.len() as u32).to_le_bytes());
            map.extend_from_slice(s.as_bytes());
        }
        body.extend_from_slice(&(map.len() as u32).to_le_bytes());
        body.extend_from_slice(&map);
        let c = ChannelRecord::parse(&body).expect("parses");
        assert_eq!((c.id, c.schema_id, c.topic.as_str()), (3, 1, "/a"));
        assert_eq!(c.metadata.get("k").map(String::as_str), Some("v"));
    }
}
