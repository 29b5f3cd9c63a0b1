//! Blackboards as Shoal uses them: a [`WriteBoard`] this process writes (created under the first
//! free generation of its name), a [`ReadBoard`] of a peer's, and [`follow_board`], which moves
//! a reader to the board a restarted peer announces in the gate page.
//!
//! A board is generic over its iceoryx2 service type: the processes' own ports are
//! `ipc::Service` (single-threaded, the cheapest); a host bridge writes from Zenoh's callback
//! threads and so uses `ipc_threadsafe::Service`, the same shared memory behind a mutex-guarded
//! handle (the two types differ only in that policy, so their ports meet on one board).

use super::error::{ipc, ProtocolError};
use super::names::{Board, Key, Limits};
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::BlackboardCreateError;
use iceoryx2::service::Service;
use std::cell::Cell;

/// Attempts at a fresh board name before giving up (see [`WriteBoard::create`]).
const BOARD_GENERATIONS: u32 = 64;

/// A board this process writes, and its entries in the order they were created.
pub(crate) struct WriteBoard<V: Copy + 'static, S: Service = ipc::Service> {
    // Field order is drop order: the entries before their writer, the writer before its service.
    pub(crate) entries: Vec<EntryHandleMut<S, Key, V>>,
    _writer: Writer<S, Key>,
    _board: Board<S>,
    /// Generation of the board (its name's last part).
    pub(crate) generation: u32,
}

impl<V: Copy + ZeroCopySend + std::fmt::Debug + 'static, S: Service> WriteBoard<V, S> {
    /// Creates a board holding `entries` (key, initial value), named `name(g)` for the first
    /// generation g >= `first` not taken (a process started again with an incarnation whose
    /// board a dead process left behind writes the next one), and this process's writer.
    pub(crate) fn create(
        node: &Node<S>,
        name: impl Fn(u32) -> String,
        first: u32,
        limits: &Limits,
        entries: &[(Key, V)],
    ) -> Result<Self, ProtocolError> {
        let mut generation = first;
        let (board, name) = loop {
            let full = name(generation);
            let service = ServiceName::new(&full).map_err(ipc(format!("service name {full}")))?;
            let mut creator = node
                .service_builder(&service)
                .blackboard_creator::<Key>()
                .max_readers(limits.readers)
                .max_nodes(limits.nodes);
            for &(key, value) in entries {
                creator = creator.add::<V>(key, value);
            }
            match creator.create() {
                Ok(board) => break (board, full),
                Err(BlackboardCreateError::AlreadyExists)
                    if generation < first.saturating_add(BOARD_GENERATIONS) =>
                {
                    generation += 1;
                }
                Err(e) => return Err(ipc(format!("creating {full}"))(e)),
            }
        };
        let writer = board
            .writer_builder()
            .create()
            .map_err(ipc(format!("writer of {name}")))?;
        let handles = entries
            .iter()
            .map(|(key, _)| {
                writer
                    .entry::<V>(key)
                    .map_err(ipc(format!("entry {key} of {name}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            entries: handles,
            _writer: writer,
            _board: board,
            generation,
        })
    }
}

/// A peer's board as this process reads it: one entry, and the value last handed on.
pub(crate) struct ReadBoard<V: Copy + 'static> {
    /// Generation of the board (its name's last part).
    pub(crate) generation: u32,
    // Field order is drop order: the entry before its reader, the reader before its service.
    entry: EntryHandle<ipc::Service, Key, V>,
    _reader: Reader<ipc::Service, Key>,
    _board: Board,
    last: V,
}

impl<V: Copy + ZeroCopySend + std::fmt::Debug + 'static> ReadBoard<V> {
    pub(crate) fn open(
        node: &Node<ipc::Service>,
        name: &str,
        limits: Limits,
        key: Key,
        generation: u32,
        unwritten: V,
    ) -> Result<Self, ProtocolError> {
        let (board, reader) = open_reader(node, name, &limits)?;
        let entry = reader
            .entry::<V>(&key)
            .map_err(ipc(format!("entry {key} of {name}")))?;
        Ok(Self {
            generation,
            entry,
            _reader: reader,
            _board: board,
            last: unwritten,
        })
    }

    /// The entry's value if it changed since the last call (`same`: bit-equality).
    pub(crate) fn fresh(&mut self, same: impl Fn(&V, &V) -> bool) -> Option<V> {
        let v = *self.entry.get();
        if same(&v, &self.last) {
            return None;
        }
        self.last = v;
        Some(v)
    }
}

/// A peer's board of many entries as this process reads it (the medium board: one entry per
/// vehicle).
pub(crate) struct ReadEntries<V: Copy + 'static> {
    /// Generation of the board (its name's last part).
    pub(crate) generation: u32,
    // Field order is drop order: the entries before their reader, the reader before its service.
    entries: Vec<EntryHandle<ipc::Service, Key, V>>,
    _reader: Reader<ipc::Service, Key>,
    _board: Board,
}

impl<V: Copy + ZeroCopySend + std::fmt::Debug + 'static> ReadEntries<V> {
    pub(crate) fn open(
        node: &Node<ipc::Service>,
        name: &str,
        limits: Limits,
        keys: impl Iterator<Item = Key>,
        generation: u32,
    ) -> Result<Self, ProtocolError> {
        let (board, reader) = open_reader(node, name, &limits)?;
        let entries = keys
            .map(|key| {
                reader
                    .entry::<V>(&key)
                    .map_err(ipc(format!("entry {key} of {name}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            generation,
            entries,
            _reader: reader,
            _board: board,
        })
    }

    /// Entry `i`'s value now.
    pub(crate) fn get(&self, i: usize) -> Option<V> {
        self.entries.get(i).map(|e| *e.get())
    }
}

/// Opens the board `name` and a reader of it.
fn open_reader(
    node: &Node<ipc::Service>,
    name: &str,
    limits: &Limits,
) -> Result<(Board, Reader<ipc::Service, Key>), ProtocolError> {
    let service = ServiceName::new(name).map_err(ipc(format!("service name {name}")))?;
    let board = node
        .service_builder(&service)
        .blackboard_opener::<Key>()
        .max_readers(limits.readers)
        .max_nodes(limits.nodes)
        .open()
        .map_err(ipc(format!("opening {name}")))?;
    let reader = board
        .reader_builder()
        .create()
        .map_err(ipc(format!("reader of {name}")))?;
    Ok((board, reader))
}

/// `board` if it is the one `word` (a gate board word: generation + 1, 0 for none) announces,
/// else the announced one, opened now. A board that cannot be opened is reported once per word
/// and left closed (its writer died before it was usable; its successor announces a new one).
pub(crate) fn follow_board<V: Copy + ZeroCopySend + std::fmt::Debug + 'static>(
    board: &mut Option<ReadBoard<V>>,
    failed_word: &Cell<u32>,
    word: u32,
    open: impl FnOnce(u32) -> Result<ReadBoard<V>, ProtocolError>,
) {
    if word == 0 || board.as_ref().is_some_and(|b| b.generation + 1 == word) {
        return;
    }
    match open(word - 1) {
        Ok(b) => *board = Some(b),
        Err(e) => {
            if failed_word.replace(word) != word {
                tracing::warn!(error = %e, "a peer announced a board that cannot be opened");
            }
        }
    }
}
