//! Which modules share a wire, and the rules of a Dynamixel chain: several servos on one port
//! (wheels sharing one bus), each with its own id, all at the port's one baud rate.

use std::collections::HashMap;
use std::ops::Range;
use std::path::PathBuf;

use rig_drivers::dynamixel::timing::BAUD_RATES;

use super::build::Ctx;
use super::raw::RawModule;
use super::{ModuleConfig, RigConfig, Transport};
use toml::Spanned;

/// Servos on one serial port: one Dynamixel bus, read and written as one chain each tick.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DynamixelChain {
    /// The port, e.g. `/dev/ttyUSB0`.
    pub port: PathBuf,
    /// The chain's baud rate (every servo on it runs at this rate).
    pub baud: u32,
    /// Indices into [`RigConfig::modules`] of its servos, in file order.
    pub modules: Vec<usize>,
    /// Read with Fast Sync Read (0x8A) instead of Sync Read.
    pub fast_sync_read: bool,
}

impl RigConfig {
    /// The Dynamixel chains: the `kind = "dynamixel"` modules grouped by port, in the order
    /// their first module appears in the file.
    pub fn dynamixel_chains(&self) -> Vec<DynamixelChain> {
        let mut chains: Vec<DynamixelChain> = Vec::new();
        for (i, m) in self.modules.iter().enumerate() {
            let Transport::Dynamixel {
                port,
                baud,
                fast_sync_read,
            } = &m.transport
            else {
                continue;
            };
            match chains.iter_mut().find(|c| &c.port == port) {
                Some(c) => c.modules.push(i),
                None => chains.push(DynamixelChain {
                    port: port.clone(),
                    baud: *baud,
                    modules: vec![i],
                    fast_sync_read: *fast_sync_read,
                }),
            }
        }
        chains
    }
}

/// Where a module's keys are, to point at the one that clashes.
pub(super) struct ModuleSpans {
    id: Range<usize>,
    baud: Option<Range<usize>>,
    fast_sync_read: Option<Range<usize>>,
    kind: Range<usize>,
}

/// The spans of every module's keys, by name (names are unique once the file is valid).
pub(super) fn module_spans(raw: &[Spanned<RawModule>]) -> HashMap<String, ModuleSpans> {
    raw.iter()
        .map(|m| {
            let m = m.get_ref();
            let spans = ModuleSpans {
                id: m.id.span(),
                baud: m.baud.as_ref().map(Spanned::span),
                fast_sync_read: m.fast_sync_read.as_ref().map(Spanned::span),
                kind: m.kind.span(),
            };
            (m.name.get_ref().clone(), spans)
        })
        .collect()
}

/// A Dynamixel baud rate must be one the servo can be set to (Baud Rate(8) codes 0…7).
pub(super) fn check_baud(cx: &mut Ctx<'_>, baud: &Spanned<i64>) -> bool {
    let b = *baud.get_ref();
    if BAUD_RATES.iter().any(|&r| i64::from(r) == b) {
        return true;
    }
    let list: Vec<String> = BAUD_RATES.iter().map(u32::to_string).collect();
    cx.err(
        baud.span(),
        format!(
            "a Dynamixel servo cannot run at {b} baud; its Baud Rate(8) offers {}",
            list.join(", ")
        ),
    );
    false
}

/// A servo already seen on a chain's port, to name it in a clash.
struct Seen {
    name: String,
    id: u8,
    baud: u32,
    fast_sync_read: bool,
    line: usize,
}

/// One module per serial port for rig's protocol, one id per CAN interface, and on a Dynamixel
/// port a chain: distinct ids, one baud rate, no module of another kind.
pub(super) fn check_wires(
    cx: &mut Ctx<'_>,
    modules: &[(ModuleConfig, Range<usize>)],
    spans: &HashMap<String, ModuleSpans>,
) {
    // key → (first module's name, its line, whether it is a Dynamixel servo)
    let mut wires: HashMap<String, (String, usize, bool)> = HashMap::new();
    // port → servos so far
    let mut chains: HashMap<PathBuf, Vec<Seen>> = HashMap::new();
    for (m, span) in modules {
        let line = super::line_col(cx.text, span.start).0;
        let (key, dynamixel) = match &m.transport {
            Transport::Serial { port, .. } => (format!("port {}", port.display()), false),
            Transport::Dynamixel { port, .. } => (format!("port {}", port.display()), true),
            Transport::Can { interface } => (format!("id {} on {interface}", m.id), false),
            // Mock modules share rig's in-process link, where the id is what tells them apart.
            Transport::Mock { .. } => (format!("id {} on the mock link", m.id), false),
        };
        match wires.get(&key) {
            Some((_, _, true)) if dynamixel => {}
            Some((first, first_line, _)) => {
                let message = format!(
                    "module `{}` uses {key} like module `{first}` (line {first_line}); each needs its own",
                    m.name
                );
                cx.err(span.clone(), message);
                continue;
            }
            None => {
                wires.insert(key, (m.name.clone(), line, dynamixel));
            }
        }
        let Transport::Dynamixel {
            port,
            baud,
            fast_sync_read,
        } = &m.transport
        else {
            continue;
        };
        let chain = chains.entry(port.clone()).or_default();
        let at = spans.get(&m.name);
        if let Some(Seen {
            name: other,
            line: other_line,
            ..
        }) = chain.iter().find(|s| s.id == m.id)
        {
            cx.err(
                at.map_or(span.clone(), |s| s.id.clone()),
                format!(
                    "module `{}` has id {} like module `{other}` (line {other_line}) on the \
                     Dynamixel chain at {}; servos on one port need distinct ids",
                    m.name,
                    m.id,
                    port.display()
                ),
            );
        }
        if let Some(Seen {
            name: first,
            baud: first_baud,
            fast_sync_read: first_fast,
            line: first_line,
            ..
        }) = chain.first()
        {
            if first_fast != fast_sync_read {
                let place = at.map_or(span.clone(), |s| {
                    s.fast_sync_read.clone().unwrap_or(s.kind.clone())
                });
                cx.err(
                    place,
                    format!(
                        "module `{}` sets fast_sync_read = {fast_sync_read} on {} but module \
                         `{first}` (line {first_line}) {first_fast}; a Dynamixel chain is read \
                         one way, so give every servo on the port the same value",
                        m.name,
                        port.display()
                    ),
                );
            }
            if first_baud != baud {
                let place = at.map_or(span.clone(), |s| s.baud.clone().unwrap_or(s.kind.clone()));
                cx.err(
                    place,
                    format!(
                        "module `{}` runs {} at {baud} baud but module `{first}` (line \
                         {first_line}) at {first_baud}; a Dynamixel chain has one baud rate",
                        m.name,
                        port.display()
                    ),
                );
            }
        }
        chain.push(Seen {
            name: m.name.clone(),
            id: m.id,
            baud: *baud,
            fast_sync_read: *fast_sync_read,
            line,
        });
    }
}
