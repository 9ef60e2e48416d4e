//! The allocation table: which unique ID has which node ID, so a node gets
//! the same ID after a restart of either side. Kept in place, one slot per
//! node ID, so looking up and granting never allocate.
//!
//! On disk it is text, one entry per line, `<32 hex digits> <node ID>`,
//! `#` starting a comment; the shell writes it whole (write, then rename).

use core::fmt;

use crate::dronecan::{NodeId, UniqueId};

/// Unique ID by node ID.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AllocationTable {
    by_node: [Option<UniqueId>; 128],
}

impl Default for AllocationTable {
    fn default() -> Self {
        Self {
            by_node: [None; 128],
        }
    }
}

/// Why a table file was refused (line numbers from 1).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TableError {
    /// A line is not `<32 hex digits> <node ID>`.
    #[error("line {line}: `{text}` is not `<unique ID: 32 hex digits> <node ID: 1..=127>`")]
    Malformed {
        /// The line number.
        line: usize,
        /// The line.
        text: String,
    },
    /// Two lines give the same node ID.
    #[error("line {line}: node ID {node_id} is already given to another unique ID")]
    DuplicateNodeId {
        /// The line number.
        line: usize,
        /// The node ID.
        node_id: NodeId,
    },
    /// Two lines give the same unique ID.
    #[error("line {line}: unique ID {unique_id} is listed twice")]
    DuplicateUniqueId {
        /// The line number.
        line: usize,
        /// The unique ID, as hex.
        unique_id: HexId,
    },
}

/// A unique ID printed as 32 lowercase hex digits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HexId(pub UniqueId);

impl fmt::Display for HexId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        HexBytes(&self.0).fmt(f)
    }
}

/// Bytes printed as lowercase hex, two digits each (unique IDs and their
/// prefixes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HexBytes<'a>(pub &'a [u8]);

impl fmt::Display for HexBytes<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|byte| write!(f, "{byte:02x}"))
    }
}

impl HexId {
    /// Reads 32 hex digits (either case) back into a unique ID.
    pub fn parse(text: &str) -> Option<UniqueId> {
        parse_hex_id(text)
    }
}

fn parse_hex_id(text: &str) -> Option<UniqueId> {
    if text.len() != 32 || !text.is_ascii() {
        return None;
    }
    let mut id = [0u8; 16];
    for (index, byte) in id.iter_mut().enumerate() {
        *byte = u8::from_str_radix(text.get(2 * index..2 * index + 2)?, 16).ok()?;
    }
    Some(id)
}

impl AllocationTable {
    /// The node ID given to `unique_id`, if any.
    pub fn node_of(&self, unique_id: &UniqueId) -> Option<NodeId> {
        self.by_node
            .iter()
            .position(|entry| entry.as_ref() == Some(unique_id))
            .and_then(|index| NodeId::new(index as u8).ok())
    }

    /// The unique ID `node_id` is given to, if any.
    pub fn unique_id_of(&self, node_id: NodeId) -> Option<&UniqueId> {
        self.by_node
            .get(usize::from(node_id.get()))
            .and_then(Option::as_ref)
    }

    /// Gives `node_id` to `unique_id`, replacing whatever either had.
    pub fn assign(&mut self, unique_id: UniqueId, node_id: NodeId) {
        for entry in &mut self.by_node {
            if entry.as_ref() == Some(&unique_id) {
                *entry = None;
            }
        }
        if let Some(entry) = self.by_node.get_mut(usize::from(node_id.get())) {
            *entry = Some(unique_id);
        }
    }

    /// Every entry, by node ID.
    pub fn entries(&self) -> impl Iterator<Item = (NodeId, &UniqueId)> {
        self.by_node
            .iter()
            .enumerate()
            .filter_map(|(index, entry)| {
                let node = NodeId::new(index as u8).ok()?;
                entry.as_ref().map(|id| (node, id))
            })
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.by_node.iter().flatten().count()
    }

    /// True when nothing is allocated.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Reads a table file's text.
    pub fn parse(text: &str) -> Result<Self, TableError> {
        let mut table = Self::default();
        for (index, raw) in text.lines().enumerate() {
            let line = index + 1;
            let content = raw.split('#').next().unwrap_or_default().trim();
            if content.is_empty() {
                continue;
            }
            let malformed = || TableError::Malformed {
                line,
                text: raw.to_string(),
            };
            let mut fields = content.split_whitespace();
            let (Some(id_text), Some(node_text), None) =
                (fields.next(), fields.next(), fields.next())
            else {
                return Err(malformed());
            };
            let unique_id = parse_hex_id(id_text).ok_or_else(malformed)?;
            let node_id = node_text
                .parse::<u8>()
                .ok()
                .and_then(|value| NodeId::new(value).ok())
                .ok_or_else(malformed)?;
            if table.unique_id_of(node_id).is_some() {
                return Err(TableError::DuplicateNodeId { line, node_id });
            }
            if table.node_of(&unique_id).is_some() {
                return Err(TableError::DuplicateUniqueId {
                    line,
                    unique_id: HexId(unique_id),
                });
            }
            table.assign(unique_id, node_id);
        }
        Ok(table)
    }

    /// The table file's text, entries by node ID.
    pub fn to_text(&self) -> String {
        let mut text =
            String::from("# quadrig DroneCAN node ID allocation table: <unique ID> <node ID>\n");
        for (node, unique_id) in self.entries() {
            text.push_str(&format!("{} {node}\n", HexId(*unique_id)));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    #[test]
    fn text_round_trips_and_lookups_agree() {
        let mut table = AllocationTable::default();
        table.assign([0xAB; 16], node(125));
        table.assign(*b"0123456789abcdef", node(7));
        let text = table.to_text();
        assert_eq!(
            text,
            "# quadrig DroneCAN node ID allocation table: <unique ID> <node ID>\n\
             30313233343536373839616263646566 7\n\
             abababababababababababababababab 125\n"
        );
        let read = AllocationTable::parse(&text).unwrap();
        assert_eq!(read, table);
        assert_eq!(read.node_of(&[0xAB; 16]), Some(node(125)));
        assert_eq!(read.unique_id_of(node(7)), Some(b"0123456789abcdef"));
        assert_eq!(read.node_of(&[0; 16]), None);
        assert_eq!(read.len(), 2);
    }

    #[test]
    fn assigning_moves_a_unique_id() {
        let mut table = AllocationTable::default();
        table.assign([1; 16], node(10));
        table.assign([1; 16], node(11));
        assert_eq!(table.node_of(&[1; 16]), Some(node(11)));
        assert_eq!(table.unique_id_of(node(10)), None);
        assert_eq!(table.len(), 1);
    }

    #[test]
    fn bad_files_name_the_line() {
        let id = "000102030405060708090a0b0c0d0e0f";
        assert_eq!(
            AllocationTable::parse(&format!("# c\n\n{id} 5 # esc\n{id}0 6\n")),
            Err(TableError::Malformed {
                line: 4,
                text: format!("{id}0 6")
            })
        );
        for bad in [
            "0 5",
            &format!("{id} 0"),
            &format!("{id} 128"),
            id,
            &format!("{id} 5 6"),
        ] {
            assert!(
                matches!(
                    AllocationTable::parse(bad),
                    Err(TableError::Malformed { line: 1, .. })
                ),
                "{bad}"
            );
        }
        assert_eq!(
            AllocationTable::parse(&format!("{id} 5\nffffffffffffffffffffffffffffffff 5\n")),
            Err(TableError::DuplicateNodeId {
                line: 2,
                node_id: node(5)
            })
        );
        let error = AllocationTable::parse(&format!("{id} 5\n{id} 6\n")).unwrap_err();
        assert_eq!(
            error.to_string(),
            format!("line 2: unique ID {id} is listed twice")
        );
    }
}
