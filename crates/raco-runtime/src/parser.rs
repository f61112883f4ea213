//! Type cue parser: which LG-UVI category an instruction's target belongs to.
//!
//! The paper: "A lightweight parser normalizes explicit object names and common aliases in the
//! instruction into the object categories used by LG-UVI. If no category cue can be identified,
//! type filtering is disabled." Instructions are CityNav/CityRefer descriptions of one target
//! object, usually with landmarks around it ("The small asphalt car park near the grey car."), so
//! the parser must tell the target's noun from the landmarks' nouns.
//!
//! # The rule
//!
//! 1. **Pick the sentence.** The text is cut into sentences at `. ! ? ;` (not after "St." and
//!    similar title abbreviations, not inside "2.5"). If a later sentence only confirms ("That is
//!    the target."), the sentence before it is used. Otherwise a sentence whose subject is "the
//!    target" / "the goal" / "the destination" is used. Otherwise the first sentence with a
//!    non-empty target phrase. When the chosen phrase names no category, a later "It is a …"
//!    sentence may still supply it.
//! 2. **Find the target phrase** in that sentence:
//!    - a sentence that opens with a relation ("Close to the silver car, there is a sedan.")
//!      puts its target after "there is/are", else after the first comma;
//!    - `<subject> is a/an/the <phrase>` ("Bournville Works is the building …", "The target is a
//!      block …") when the subject names no category outside proper names and holds no relation
//!      word (or is itself a fronted relation: "Next to the church is the red car");
//!    - otherwise the first noun phrase after the lead-in words ("look for a", "find the", "go to
//!      the", "fly to the", "please inspect the", "there is a", "a", "the", …).
//!
//!    The phrase ends at the first relation or connector word (near, next, beside, between,
//!    behind, across, opposite, in, on, at, along, by, close, compass words, that, which, where,
//!    located, parked, sits, lies, is, to, from, …). Exceptions: `with a(n) <1–3 words> roof`
//!    stays in the phrase but never gives a category; "of" after a part noun ("the roof of the
//!    tall tower", "a row of cars") continues into the object it names, whose noun is then the
//!    head; "parked" before any category word and a compass word before a noun are adjectives
//!    ("a parked car", "the north-west corner of the car park"); a comma between adjectives
//!    ("a large, white building") does not end the phrase.
//! 3. **Read the cue from the head noun.** Aliases are matched longest first (three, two, then one
//!    word: "car park" before "car"), case-insensitively, punctuation ignored, plurals folded
//!    ("car parks", "churches", "lorries"). The *last* alias in the phrase is the head: "grass car
//!    park" is Parking, "square building" is Building. The adjective-like aliases "green",
//!    "square" and "grass" count only as the final word of a phrase a determiner opens ("the
//!    green near the church" is Ground; "the green car" is Car; "the square one" and "the target
//!    is large and green" give nothing).
//! 4. **No category word in the target phrase → no cue.** The parser never falls back to a
//!    landmark's noun: in "The target is large and black and sits near Handsworth Masonic Hall",
//!    "Hall" names a *building next to* the target, and filtering to its category would remove
//!    the true target from the candidate pool whenever the two differ. Disabled filtering costs
//!    only precision; a wrong filter costs the episode.
//!
//! Besides the cue, [`parse`] returns the target phrase's words (for appearance/text features),
//! proper names (capitalised runs such as "St Edward's Hall", to be matched against map object
//! names), the first relation word after the target, and common-noun landmark phrases ("grey
//! car") introduced by relation words.
//!
//! # Decisions on ambiguous words
//!
//! CityRefer has four categories, so every alias maps to the nearest one:
//! - "bus", "minibus", "lorry", "truck", "van", "pickup", "taxi" → Car: the Car class holds the
//!   road vehicles seen from above; there is no separate class a bus could belong to.
//! - "garage" alone → Building (British usage: a house's garage or a workshop/petrol station);
//!   "parking garage", "multi-storey (car park)" → Parking.
//! - "park" → Ground (a green area); "car park", "carpark", "parking …" → Parking.
//! - "roof"/"rooftop" as a head noun → Building (seen from a UAV a roof is the building), but not
//!   inside "with a … roof".
//! - "flat", "court", "lot", "area", "centre", "estate" alone are not aliases: each is mostly an
//!   adjective or part of another name ("flat roof", "Crown Court", "a lot of", "city centre").
//! - Proper names are found by capitals only: in an all-lowercase instruction (some of the ~1%
//!   of CityNav records whose text differs from CityRefer's are lowercased) `proper_names` is
//!   empty and a name like "trumpington library" reads as a common-noun phrase. A named landmark
//!   never gives the cue either way, because the cue comes only from the target phrase.
//!
//! Checked against the embedded dataset's generator: every description that names a category
//! gets its object's type and every category-free one gets `None` (test
//! `embedded_dataset_parity`).

use std::ops::Range;

use lguvi_core::model::ObjectType;
use lguvi_core::model::ObjectType::{Building, Car, Ground, Parking};

/// What the parser reads out of one instruction.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ParsedInstruction {
    /// The target's category; `None` disables type filtering.
    pub cue: Option<ObjectType>,
    /// lowercase words of the target phrase (adjectives and noun), in order
    pub target_words: Vec<String>,
    /// the alias that gave the cue, e.g. "car park"
    pub cue_alias: Option<String>,
    /// Proper names mentioned (as written, trimmed), to be matched against map object names by
    /// the caller
    pub proper_names: Vec<String>,
    /// first relation word after the target phrase ("near", "between", "west", ...), lowercase
    pub relation: Option<String>,
    /// Common-noun landmark phrases introduced by a relation word, lowercase and without their
    /// article ("grey car", "asphalt car park"), in order of appearance. Proper-name landmarks
    /// are in `proper_names`.
    pub landmarks: Vec<String>,
}

/// The alias table: every word or phrase that names a category, singular and lowercase
/// (plurals are folded by the lookup). Multi-word entries win over their single words because
/// matching is longest first.
pub const ALIASES: &[(&str, ObjectType)] = &[
    // Car: every road vehicle.
    ("car", Car),
    ("vehicle", Car),
    ("automobile", Car),
    ("sedan", Car),
    ("saloon", Car),
    ("hatchback", Car),
    ("coupe", Car),
    ("convertible", Car),
    ("estate car", Car),
    ("station wagon", Car),
    ("suv", Car),
    ("jeep", Car),
    ("van", Car),
    ("minivan", Car),
    ("minibus", Car),
    ("bus", Car),
    ("truck", Car),
    ("pickup", Car),
    ("pickup truck", Car),
    ("lorry", Car),
    ("taxi", Car),
    // Parking: car parks of any surface or cover.
    ("parking", Parking),
    ("car park", Parking),
    ("carpark", Parking),
    ("parking lot", Parking),
    ("parking area", Parking),
    ("parking space", Parking),
    ("parking spot", Parking),
    ("parking bay", Parking),
    ("parking garage", Parking),
    ("parking structure", Parking),
    ("parking deck", Parking),
    ("multi-storey", Parking),
    ("multistorey", Parking),
    ("multi storey", Parking),
    ("multi-storey car park", Parking),
    // Ground: open, mostly green areas.
    ("lawn", Ground),
    ("grass", Ground),
    ("grass area", Ground),
    ("grassland", Ground),
    ("green", Ground),
    ("green area", Ground),
    ("green space", Ground),
    ("field", Ground),
    ("playing field", Ground),
    ("sports field", Ground),
    ("pitch", Ground),
    ("sports pitch", Ground),
    ("ground", Ground),
    ("open ground", Ground),
    ("open space", Ground),
    ("open area", Ground),
    ("square", Ground),
    ("open square", Ground),
    ("plaza", Ground),
    ("piazza", Ground),
    ("courtyard", Ground),
    ("yard", Ground),
    ("backyard", Ground),
    ("playground", Ground),
    ("garden", Ground),
    ("park", Ground),
    ("meadow", Ground),
    ("tennis court", Ground),
    ("basketball court", Ground),
    ("cemetery", Ground),
    ("graveyard", Ground),
    ("churchyard", Ground),
    // Building: generic nouns first, then kinds of building named in city descriptions.
    ("building", Building),
    ("house", Building),
    ("tower", Building),
    ("block", Building),
    ("office", Building),
    ("office building", Building),
    ("office block", Building),
    ("apartment", Building),
    ("flats", Building),
    ("skyscraper", Building),
    ("bungalow", Building),
    ("cottage", Building),
    ("mansion", Building),
    ("villa", Building),
    ("residence", Building),
    ("dormitory", Building),
    ("roof", Building),
    ("rooftop", Building),
    ("church", Building),
    ("chapel", Building),
    ("cathedral", Building),
    ("mosque", Building),
    ("temple", Building),
    ("hall", Building),
    ("library", Building),
    ("museum", Building),
    ("gallery", Building),
    ("theatre", Building),
    ("theater", Building),
    ("cinema", Building),
    ("school", Building),
    ("college", Building),
    ("university", Building),
    ("hospital", Building),
    ("hotel", Building),
    ("hostel", Building),
    ("pub", Building),
    ("restaurant", Building),
    ("cafe", Building),
    ("café", Building),
    ("bank", Building),
    ("shop", Building),
    ("store", Building),
    ("supermarket", Building),
    ("mall", Building),
    ("shopping centre", Building),
    ("shopping center", Building),
    ("showroom", Building),
    ("dealership", Building),
    ("station", Building),
    ("warehouse", Building),
    ("factory", Building),
    ("garage", Building),
    ("shed", Building),
    ("barn", Building),
];

/// Aliases that are also common adjectives: they name a category only as the phrase's last word.
const HEAD_ONLY: &str = "green square grass";

const DETERMINERS: &str = "a an the this that these those some any its their your our my his her";

/// Verbs of the lead-in; a preposition right after one is part of the lead-in ("go to the").
const VERBS: &str = "\
    look looking find go going fly flying head heading navigate move moving search searching \
    locate visit reach approach inspect check land proceed travel get come arrive hover stop \
    see spot identify observe view survey examine want need try trying have has take zoom \
    descend circle";

const LEAD_PREPS: &str = "to for at towards toward over into onto on above up down out";

/// Words skipped before the target phrase (besides determiners and verbs).
const LEAD_INS: &str = "\
    target goal destination object is are was there it you we i me us let's lets should must \
    can could will would may might now then first finally please kindly just";

/// Spatial relation words: they end a phrase, name the relation and introduce landmarks.
const RELATIONS: &str = "\
    near nearby next beside besides between behind across opposite in inside within on at \
    along alongside by close around adjacent facing beyond past under over above below \
    beneath among amongst outside far";

const COMPASS: &[(&str, &str)] = &[
    ("north", "north"),
    ("south", "south"),
    ("east", "east"),
    ("west", "west"),
    ("north-east", "north-east"),
    ("north-west", "north-west"),
    ("south-east", "south-east"),
    ("south-west", "south-west"),
    ("northeast", "north-east"),
    ("northwest", "north-west"),
    ("southeast", "south-east"),
    ("southwest", "south-west"),
];

/// Non-spatial words that end a phrase (relative clauses, participles, copulas).
const CONNECTORS: &str = "\
    that which who whose where when while located situated sitting sits sit lies lying lie \
    standing stands stand surrounded is are was were it there please to from for of with and \
    or but parked not just directly immediately slightly right also here you";

/// Subject words that show the `<subject> is a …` pattern is a relative clause, not a naming.
const CLAUSE_WORDS: &str =
    "that which who whose where located situated parked sitting sits lies standing stands";

/// Nouns naming a part or a group of something: "of" after them continues to the thing itself.
const PARTITIVES: &str = "\
    roof rooftop top corner edge side end middle centre center part row line group pair \
    couple cluster set bunch entrance front back left right section half area";

const ROOF_WORDS: &str = "roof roofs rooftop";

/// Titles after which a full stop does not end a sentence ("St. Mary's Church").
const ABBREVIATIONS: &str = "st dr mr mrs ms mt prof";

/// Pronouns whose "'s" is "is" ("it's a red car"), not a possessive.
const CONTRACTED: &str = "it that there here what this which";

/// Lowercase words that may join a proper name's capitalised words ("Church of the Holy Cross").
const NAME_JOINERS: &str = "of the de la upon";

/// Descriptive words; with the function words and aliases they are never a name on their own.
const ADJECTIVES: &str = "\
    white black silver grey gray red blue green yellow beige brown dark light orange purple \
    pink brick-red small medium medium-sized large big tall short long wide huge tiny little \
    rectangular round circular covered open-air open asphalt gravel paved grassy concrete \
    flat pitched one object thing something";

/// One word or comma of the instruction.
#[derive(Debug, Clone)]
struct Tok {
    /// Lowercase, typographic apostrophe folded, possessive "'s" dropped; empty for a comma.
    key: String,
    comma: bool,
    /// Byte span in the instruction.
    start: usize,
    end: usize,
    /// First letter is uppercase.
    cap: bool,
    /// Part of a proper name.
    name: bool,
}

impl Tok {
    fn word(key: String, start: usize, end: usize, cap: bool) -> Tok {
        Tok {
            key,
            comma: false,
            start,
            end,
            cap,
            name: false,
        }
    }

    fn is(&self, words: &str) -> bool {
        !self.comma && has(words, &self.key)
    }
}

type Sentence = Vec<Tok>;

/// How many instructions each thread's parse cache holds: more than a chunk of episodes
/// ([`crate::runner::DEFAULT_CHUNK`]), whose phases read each instruction again and again.
const PARSE_CACHE_ENTRIES: usize = 256;

/// The instructions a thread parsed last and their results, first-in first-out.
#[derive(Default)]
struct ParseCache {
    entries: std::collections::HashMap<String, ParsedInstruction>,
    order: std::collections::VecDeque<String>,
}

thread_local! {
    /// A run reads an episode's instruction in the runner and, at several points, in the
    /// simulated backbone; a chunk's episodes go through the stages in lock step, so the
    /// instructions of a whole chunk are read in turn.
    static PARSE_CACHE: std::cell::RefCell<ParseCache> = std::cell::RefCell::default();
}

/// Parses one instruction. Never panics; text with no recognisable structure gives `cue: None`.
/// The result depends on the text alone; a repeat of one of the thread's last
/// 256 (`PARSE_CACHE_ENTRIES`) instructions is answered from a cache.
pub fn parse(instruction: &str) -> ParsedInstruction {
    PARSE_CACHE.with(|cell| {
        if let Some(parsed) = cell.borrow().entries.get(instruction) {
            return parsed.clone();
        }
        let parsed = parse_uncached(instruction);
        let mut cache = cell.borrow_mut();
        if cache.order.len() >= PARSE_CACHE_ENTRIES
            && let Some(oldest) = cache.order.pop_front()
        {
            cache.entries.remove(&oldest);
        }
        cache.order.push_back(instruction.to_string());
        cache
            .entries
            .insert(instruction.to_string(), parsed.clone());
        parsed
    })
}

fn parse_uncached(instruction: &str) -> ParsedInstruction {
    let mut sentences = tokenize(instruction);
    let proper_names = mark_names(instruction, &mut sentences);
    let mut out = ParsedInstruction {
        proper_names,
        ..ParsedInstruction::default()
    };
    let target = find_target(&sentences);
    if let Some(t) = &target
        && let Some(toks) = sentences.get(t.sentence)
    {
        if let Some((alias, ty)) = head(toks, t.np.head_words()) {
            out.cue = Some(ty);
            out.cue_alias = Some(alias.to_string());
        }
        let mut idx: Vec<usize> = t.np.words.iter().chain(&t.np.roof).copied().collect();
        idx.sort_unstable();
        out.target_words = idx
            .iter()
            .filter_map(|&i| toks.get(i).map(|w| w.key.clone()))
            .collect();
        out.relation = relation_after(&sentences, t.sentence, t.np.end).or(t.fronted.clone());
    }
    let target_at = target.as_ref().map(|t| (t.sentence, t.np.start..t.np.end));
    out.landmarks = landmarks(&sentences, target_at);
    out
}

/// The category cue alone: `None` means type filtering is off.
pub fn type_cue(instruction: &str) -> Option<ObjectType> {
    parse(instruction).cue
}

/// Looks a word or phrase up in [`ALIASES`]: case-insensitive, punctuation and possessives
/// ignored, plural of the last word folded, hyphens read as spaces ("car-park").
pub fn alias_category(word_or_phrase: &str) -> Option<ObjectType> {
    let words: Vec<String> = word_or_phrase
        .split(|c: char| !(c.is_alphanumeric() || matches!(c, '-' | '\'' | '’')))
        .filter(|w| !w.is_empty())
        .map(|w| word_key(&w.to_lowercase().replace('’', "'")))
        .collect();
    if words.is_empty() {
        return None;
    }
    lookup(&words.join(" ")).map(|(_, ty)| ty)
}

fn word_key(lower: &str) -> String {
    lower.strip_suffix("'s").unwrap_or(lower).to_string()
}

fn lookup(phrase: &str) -> Option<(&'static str, ObjectType)> {
    let spaced;
    let forms: &[&str] = if phrase.contains('-') {
        spaced = phrase.replace('-', " ");
        &[phrase, spaced.as_str()]
    } else {
        // Without a hyphen the spaced form is the phrase itself: one pass answers for both.
        &[phrase]
    };
    for &p in forms {
        if let Some(hit) = alias(p) {
            return Some(hit);
        }
        let ies = p.strip_suffix("ies").and_then(|s| {
            let mut y = String::with_capacity(s.len() + 1);
            y.push_str(s);
            y.push('y');
            alias(&y)
        });
        let hit = ies
            .or_else(|| p.strip_suffix("es").and_then(alias))
            .or_else(|| p.strip_suffix('s').and_then(alias));
        if hit.is_some() {
            return hit;
        }
    }
    None
}

/// The entry of [`ALIASES`] spelt exactly `p` (the first, were one spelt twice).
fn alias(p: &str) -> Option<(&'static str, ObjectType)> {
    static TABLE: std::sync::OnceLock<std::collections::HashMap<&'static str, ObjectType>> =
        std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = std::collections::HashMap::with_capacity(ALIASES.len());
        for &(a, ty) in ALIASES {
            t.entry(a).or_insert(ty);
        }
        t
    });
    table.get_key_value(p).map(|(a, ty)| (*a, *ty))
}

fn tokenize(text: &str) -> Vec<Sentence> {
    let chars: Vec<(usize, char)> = text.char_indices().collect();
    let at = |j: usize| chars.get(j).map(|x| x.1);
    let mut sentences = Vec::new();
    let mut cur: Sentence = Vec::new();
    let mut i = 0;
    while let Some(&(start, c)) = chars.get(i) {
        if c.is_alphanumeric() {
            let mut j = i + 1;
            while let Some(cj) = at(j) {
                if cj.is_alphanumeric() {
                    j += 1;
                    continue;
                }
                let joins = match cj {
                    '-' | '\'' | '’' => true,
                    '.' => {
                        at(j - 1).is_some_and(|p| p.is_ascii_digit())
                            && at(j + 1).is_some_and(|n| n.is_ascii_digit())
                    }
                    _ => false,
                };
                if joins && at(j + 1).is_some_and(char::is_alphanumeric) {
                    j += 2;
                } else {
                    break;
                }
            }
            let end = chars.get(j).map_or(text.len(), |x| x.0);
            push_word(&mut cur, text, start, end);
            i = j;
            continue;
        }
        match c {
            ',' => cur.push(Tok {
                key: String::new(),
                comma: true,
                start,
                end: start + 1,
                cap: false,
                name: false,
            }),
            '.' | '!' | '?' | ';' => {
                let abbrev = c == '.' && cur.last().is_some_and(|t| t.is(ABBREVIATIONS));
                if !abbrev && !cur.is_empty() {
                    sentences.push(std::mem::take(&mut cur));
                }
            }
            _ => {}
        }
        i += 1;
    }
    if !cur.is_empty() {
        sentences.push(cur);
    }
    sentences
}

fn push_word(cur: &mut Sentence, text: &str, start: usize, end: usize) {
    let Some(raw) = text.get(start..end) else {
        return;
    };
    let lower = raw.to_lowercase().replace('’', "'");
    let cap = raw.chars().next().is_some_and(char::is_uppercase);
    if let Some(base) = lower.strip_suffix("'s")
        && has(CONTRACTED, base)
    {
        cur.push(Tok::word(base.to_string(), start, end, cap));
        cur.push(Tok::word("is".to_string(), start, end, false));
        return;
    }
    cur.push(Tok::word(word_key(&lower), start, end, cap));
}

/// Whether `key` is one of the space-separated words of `set`: an occurrence of `key` with
/// whitespace (or an end of `set`) on both sides. (A rejected occurrence cannot hide a word: a
/// word starts after whitespace, which a key has none of.)
fn has(set: &str, key: &str) -> bool {
    if key.is_empty() || key.contains(char::is_whitespace) {
        return false;
    }
    set.match_indices(key).any(|(i, _)| {
        let before = set[..i].chars().next_back().is_none_or(char::is_whitespace);
        let after = set[i + key.len()..]
            .chars()
            .next()
            .is_none_or(char::is_whitespace);
        before && after
    })
}

fn compass(key: &str) -> Option<&'static str> {
    COMPASS.iter().find(|(k, _)| *k == key).map(|(_, c)| *c)
}

fn is_function(key: &str) -> bool {
    [
        DETERMINERS,
        VERBS,
        LEAD_PREPS,
        LEAD_INS,
        RELATIONS,
        CONNECTORS,
    ]
    .iter()
    .any(|set| has(set, key))
        || compass(key).is_some()
}

fn is_common(key: &str) -> bool {
    is_function(key)
        || has(ADJECTIVES, key)
        || key.ends_with("-shaped")
        || key.ends_with("-sized")
        || lookup(key).is_some()
}

fn is_terminator(key: &str) -> bool {
    has(RELATIONS, key) || has(CONNECTORS, key) || compass(key).is_some()
}

/// Marks proper-name tokens and returns the names as written. A name is a run of capitalised
/// words (lowercase joiners allowed inside) after dropping function words from its front ("The",
/// "Near", "North-west of"); it needs two words, or one that is not a common word ("SUV" and
/// "L-shaped" are not names, "Tesco" is).
fn mark_names(text: &str, sentences: &mut [Sentence]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for toks in sentences.iter_mut() {
        let mut i = 0;
        while i < toks.len() {
            let is_cap = |j: usize| toks.get(j).is_some_and(|t| !t.comma && t.cap);
            if !is_cap(i) {
                i += 1;
                continue;
            }
            let mut run = vec![i];
            let mut j = i + 1;
            loop {
                if is_cap(j) {
                    run.push(j);
                    j += 1;
                    continue;
                }
                let mut k = j;
                while k < j + 2 && toks.get(k).is_some_and(|t| !t.cap && t.is(NAME_JOINERS)) {
                    k += 1;
                }
                if k > j && is_cap(k) {
                    run.extend(j..=k);
                    j = k + 1;
                    continue;
                }
                break;
            }
            let skip = run
                .iter()
                .take_while(|&&r| toks.get(r).is_some_and(|t| is_function(&t.key)))
                .count();
            let kept = run.get(skip..).unwrap_or_default();
            let is_name = match kept {
                [] => false,
                [one] => toks.get(*one).is_some_and(|t| !is_common(&t.key)),
                _ => true,
            };
            if is_name && let (Some(&first), Some(&last)) = (kept.first(), kept.last()) {
                for &r in kept {
                    if let Some(t) = toks.get_mut(r) {
                        t.name = true;
                    }
                }
                let span = toks
                    .get(first)
                    .zip(toks.get(last))
                    .and_then(|(a, b)| text.get(a.start..b.end));
                if let Some(span) = span {
                    let name = span.split_whitespace().collect::<Vec<_>>().join(" ");
                    if !names.contains(&name) {
                        names.push(name);
                    }
                }
            }
            i = j;
        }
    }
    names
}

/// A noun phrase: token indices of its words (articles, "and" and commas left out).
#[derive(Debug, Clone, Default)]
struct Np {
    /// First token after the leading determiners.
    start: usize,
    words: Vec<usize>,
    /// Words before this position describe a part ("roof of …"); the head is read after it.
    head_from: usize,
    /// The words of a "with a … roof" suffix: target words, never a category.
    roof: Vec<usize>,
    /// Index of the token that ended the phrase (or the sentence length).
    end: usize,
}

impl Np {
    fn head_words(&self) -> &[usize] {
        self.words.get(self.head_from..).unwrap_or_default()
    }
}

fn key_at(toks: &[Tok], i: usize) -> &str {
    toks.get(i)
        .filter(|t| !t.comma)
        .map_or("", |t| t.key.as_str())
}

fn skip_determiners(toks: &[Tok], mut i: usize) -> usize {
    while toks.get(i).is_some_and(|t| t.is(DETERMINERS)) {
        i += 1;
    }
    i
}

/// The longest alias starting at `words[p]`: (words used, alias, category).
fn alias_at(toks: &[Tok], words: &[usize], p: usize) -> Option<(usize, &'static str, ObjectType)> {
    (1..=3).rev().find_map(|len| {
        let span = words.get(p..p + len)?;
        let phrase: Vec<&str> = span.iter().map(|&i| key_at(toks, i)).collect();
        lookup(&phrase.join(" ")).map(|(alias, ty)| (len, alias, ty))
    })
}

/// The head alias of a phrase: its last alias. A head-only alias ("green") counts only as the
/// last word of a phrase that a determiner introduces: "the green" is a place, "the target is
/// large and green" an adjective.
fn head(toks: &[Tok], words: &[usize]) -> Option<(&'static str, ObjectType)> {
    let determined = words
        .first()
        .and_then(|&w| w.checked_sub(1))
        .and_then(|w| toks.get(w))
        .is_some_and(|t| t.is(DETERMINERS));
    let mut best = None;
    let mut p = 0;
    while p < words.len() {
        match alias_at(toks, words, p) {
            Some((len, alias, ty)) => {
                if !has(HEAD_ONLY, alias) || (determined && p + len == words.len()) {
                    best = Some((alias, ty));
                }
                p += len;
            }
            None => p += 1,
        }
    }
    best
}

/// `with (a|an|the) <up to 3 words> roof`: the indices of the words kept and the index after.
fn roof_suffix(toks: &[Tok], with_at: usize) -> Option<(Vec<usize>, usize)> {
    let mut j = with_at + 1;
    if toks.get(j).is_some_and(|t| t.is("a an the")) {
        j += 1;
    }
    let mut kept = Vec::new();
    while kept.len() <= 3 {
        let t = toks.get(j)?;
        if t.comma {
            return None;
        }
        if t.is(ROOF_WORDS) {
            kept.push(j);
            return Some((kept, j + 1));
        }
        if is_terminator(&t.key) {
            return None;
        }
        kept.push(j);
        j += 1;
    }
    None
}

/// Reads a noun phrase from `from`. A landmark phrase also ends at "and"/"or" and commas.
fn read_np(toks: &[Tok], from: usize, landmark: bool) -> Np {
    let start = skip_determiners(toks, from);
    let mut np = Np {
        start,
        ..Np::default()
    };
    let mut i = start;
    while let Some(t) = toks.get(i) {
        let has_head = head(toks, np.head_words()).is_some();
        if t.comma {
            // "a large, white building": a comma inside the adjectives, before any noun.
            let continues = !landmark
                && !has_head
                && toks.get(i + 1).is_some_and(|n| {
                    !n.comma && !is_terminator(&n.key) && !has(LEAD_INS, n.key.as_str())
                });
            if continues {
                i += 1;
                continue;
            }
            break;
        }
        match t.key.as_str() {
            "with" => match roof_suffix(toks, i) {
                Some((kept, next)) => {
                    np.roof.extend(kept);
                    i = next;
                }
                None => break,
            },
            "of" => {
                let part = np
                    .words
                    .last()
                    .is_some_and(|&w| toks.get(w).is_some_and(|x| x.is(PARTITIVES)));
                if !part {
                    break;
                }
                np.head_from = np.words.len();
                i = skip_determiners(toks, i + 1);
            }
            // "the north-west corner": a compass word before a noun is an adjective.
            k if np.words.is_empty()
                && compass(k).is_some()
                && toks
                    .get(i + 1)
                    .is_some_and(|n| !n.comma && !is_terminator(&n.key)) =>
            {
                np.words.push(i);
                i += 1;
            }
            "parked" if !has_head => {
                np.words.push(i);
                i += 1;
            }
            "and" | "or" => {
                if landmark || has_head {
                    break;
                }
                i += 1;
            }
            k if is_terminator(k) => break,
            _ => {
                np.words.push(i);
                i += 1;
            }
        }
    }
    np.end = i;
    np
}

/// The relation word at `i`, canonical: "not far from" → "near", "in front of" → "front",
/// "to the left of" → "left", "on the south-west side of" → "south-west".
fn relation_at(toks: &[Tok], i: usize) -> Option<String> {
    let k = key_at(toks, i);
    let k1 = key_at(toks, i + 1);
    let k2 = key_at(toks, i + 2);
    let k3 = key_at(toks, i + 3);
    let sided = ["side", "part", "corner", "end", "edge", "area"];
    let r = match k {
        "not" if k1 == "far" => "near",
        "in" if k1 == "front" => "front",
        "to" if k1 == "the" && (k2 == "left" || k2 == "right") => k2,
        "on" | "in" | "at" if k1 == "the" && compass(k2).is_some() && sided.contains(&k3) => {
            compass(k2)?
        }
        _ => match compass(k) {
            Some(c) => c,
            None if has(RELATIONS, k) => k,
            None => return None,
        },
    };
    Some(r.to_string())
}

fn relation_after(sentences: &[Sentence], sentence: usize, from: usize) -> Option<String> {
    sentences
        .iter()
        .enumerate()
        .skip(sentence)
        .find_map(|(si, toks)| {
            let start = if si == sentence { from } else { 0 };
            (start..toks.len()).find_map(|i| relation_at(toks, i))
        })
}

struct Target {
    sentence: usize,
    np: Np,
    /// The relation of a fronted clause ("Close to the silver car, there is …").
    fronted: Option<String>,
}

/// Word keys of a sentence, commas and "please" dropped.
fn plain_words(toks: &[Tok]) -> Vec<&str> {
    toks.iter()
        .filter(|t| !t.comma && t.key != "please")
        .map(|t| t.key.as_str())
        .collect()
}

const TARGET_NOUNS: &str = "target goal destination";

/// "That is the target." and its variants.
fn is_confirmation(toks: &[Tok]) -> bool {
    let w = plain_words(toks);
    match w.as_slice() {
        [pronoun, "is", rest @ ..] => {
            ["that", "this", "it", "which", "here"].contains(pronoun)
                && rest.len() <= 4
                && rest.iter().any(|x| has(TARGET_NOUNS, x))
                && rest
                    .iter()
                    .all(|x| has(TARGET_NOUNS, x) || has("the your our my final", x))
        }
        _ => false,
    }
}

/// "The target is …": the sentence that names the target.
fn has_target_subject(toks: &[Tok]) -> bool {
    let i = skip_determiners(toks, 0);
    toks.get(i).is_some_and(|t| t.is(TARGET_NOUNS))
        && toks.get(i + 1).is_some_and(|t| t.is("is are was"))
}

fn find_target(sentences: &[Sentence]) -> Option<Target> {
    let confirmation = sentences.iter().position(|s| is_confirmation(s));
    let candidates: Vec<usize> = match confirmation {
        Some(k) if k > 0 => vec![k - 1],
        _ => match sentences.iter().position(|s| has_target_subject(s)) {
            Some(k) => vec![k],
            None => (0..sentences.len())
                .filter(|&k| sentences.get(k).is_some_and(|s| !is_confirmation(s)))
                .collect(),
        },
    };
    let mut found = candidates.into_iter().find_map(|k| {
        let toks = sentences.get(k)?;
        let (np, fronted) = target_in(toks);
        (!np.words.is_empty()).then_some(Target {
            sentence: k,
            np,
            fronted,
        })
    })?;
    let toks = sentences.get(found.sentence)?;
    if head(toks, found.np.head_words()).is_none() {
        // "The target is large and grey. It is a house." names the category afterwards.
        let later = sentences
            .iter()
            .enumerate()
            .skip(found.sentence + 1)
            .find_map(|(k, s)| {
                let np = pronoun_np(s)?;
                head(s, np.head_words()).map(|_| (k, np))
            });
        if let Some((k, np)) = later {
            found = Target {
                sentence: k,
                np,
                fronted: None,
            };
        }
    }
    Some(found)
}

/// `It is a/an/the <phrase>`.
fn pronoun_np(toks: &[Tok]) -> Option<Np> {
    let subject = toks.first()?.is("it this that");
    let copula = toks.get(1)?.is("is");
    let article = toks.get(2)?.is("a an the");
    (subject && copula && article).then(|| read_np(toks, 2, false))
}

/// The target phrase of one sentence and the relation of a fronted clause, if any.
fn target_in(toks: &[Tok]) -> (Np, Option<String>) {
    let fronted = relation_at(toks, 0);
    let mut from = 0;
    if fronted.is_some() {
        let there = (0..toks.len())
            .find(|&i| key_at(toks, i) == "there" && matches!(key_at(toks, i + 1), "is" | "are"));
        if let Some(i) = there {
            return (read_np(toks, i + 2, false), fronted);
        }
        if let Some(c) = toks.iter().position(|t| t.comma) {
            from = c + 1;
        }
    }
    let relation_subject = fronted.is_some() && from == 0;
    if let Some(p) = copula(toks, from, relation_subject) {
        return (read_np(toks, p, false), fronted);
    }
    (read_np(toks, skip_lead_in(toks, from), false), fronted)
}

/// `<subject> is a/an/the …`: the index of the article when the subject names no category
/// outside proper names and is no relative clause (a fronted relation subject is allowed).
fn copula(toks: &[Tok], from: usize, relation_subject: bool) -> Option<usize> {
    let is_at = (from..toks.len()).find(|&i| matches!(key_at(toks, i), "is" | "are" | "was"))?;
    if !toks.get(is_at + 1)?.is("a an the") {
        return None;
    }
    let subject = toks.get(from..is_at)?;
    if subject.iter().any(|t| t.comma) {
        return None;
    }
    if !relation_subject {
        let bad = subject.iter().filter(|t| !t.name).any(|t| {
            has(RELATIONS, t.key.as_str())
                || compass(&t.key).is_some()
                || t.is(CLAUSE_WORDS)
                || lookup(&t.key).is_some()
        });
        if bad {
            return None;
        }
    }
    Some(is_at + 1)
}

fn skip_lead_in(toks: &[Tok], mut i: usize) -> usize {
    let mut after_verb = false;
    while let Some(t) = toks.get(i) {
        if t.comma {
            i += 1;
        } else if t.is(VERBS) {
            after_verb = true;
            i += 1;
        } else if after_verb && t.is(LEAD_PREPS) {
            i += 1;
        } else if t.is(DETERMINERS) || t.is(LEAD_INS) {
            after_verb = false;
            i += 1;
        } else {
            break;
        }
    }
    i
}

/// Common-noun phrases after relation words, skipping the target phrase itself.
fn landmarks(sentences: &[Sentence], target_at: Option<(usize, Range<usize>)>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for (si, toks) in sentences.iter().enumerate() {
        let in_target = |i: usize| {
            target_at
                .as_ref()
                .is_some_and(|(ts, range)| *ts == si && (range.contains(&i) || range.start == i))
        };
        for i in 0..toks.len() {
            // A relation word inside the target phrase ("the north-west corner of …") or the
            // phrase's own start introduces no landmark.
            if in_target(i) || relation_at(toks, i).is_none() {
                continue;
            }
            let mut j = i + 1;
            while toks.get(j).is_some_and(|t| t.is("to from of far front")) {
                j += 1;
            }
            loop {
                let np = read_np(toks, j, true);
                let words = np.head_words();
                let proper = words
                    .first()
                    .is_some_and(|&w| toks.get(w).is_some_and(|t| t.name));
                if !in_target(np.start) && !proper && head(toks, words).is_some() {
                    let phrase: Vec<&str> = words.iter().map(|&w| key_at(toks, w)).collect();
                    let phrase = phrase.join(" ");
                    if !out.contains(&phrase) {
                        out.push(phrase);
                    }
                }
                if toks.get(np.end).is_some_and(|t| t.is("and or")) && np.end >= j {
                    j = np.end + 1;
                } else {
                    break;
                }
            }
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::expect_used)]
mod tests {
    use super::*;

    #[track_caller]
    fn cue(text: &str, want: Option<ObjectType>) {
        assert_eq!(type_cue(text), want, "{text:?} -> {:#?}", parse(text));
    }

    #[test]
    fn the_cache_answers_as_a_fresh_parse() {
        let a = "The target is the red car parked next to the Old Library.";
        let b = "Find the parking lot south of the tower.";
        for text in [a, a, b, a, b, b] {
            assert_eq!(parse(text), parse_uncached(text), "{text}");
        }
        assert_ne!(parse(a), parse(b));
        // Past its capacity the cache drops the oldest entries and still answers right.
        let many: Vec<String> = (0..PARSE_CACHE_ENTRIES + 10)
            .map(|i| format!("Find the car number {i} near the tower."))
            .collect();
        for text in many.iter().chain(&many) {
            assert_eq!(parse(text), parse_uncached(text), "{text}");
        }
        PARSE_CACHE.with(|c| assert!(c.borrow().entries.len() <= PARSE_CACHE_ENTRIES));
        assert_eq!(parse(a), parse_uncached(a));
    }

    /// `has` and `lookup` answer as their plain definitions (split the set at whitespace; scan
    /// [`ALIASES`] with the folded forms in order) for every word of every set, every alias and
    /// its inflections, and near misses.
    #[test]
    fn fast_word_sets_and_alias_lookup_answer_as_the_plain_ones() {
        let sets = [
            HEAD_ONLY,
            DETERMINERS,
            VERBS,
            LEAD_PREPS,
            LEAD_INS,
            RELATIONS,
            CONNECTORS,
            CLAUSE_WORDS,
            PARTITIVES,
            ROOF_WORDS,
            ABBREVIATIONS,
            CONTRACTED,
            NAME_JOINERS,
            ADJECTIVES,
            TARGET_NOUNS,
        ];
        let plain_has = |set: &str, key: &str| set.split_whitespace().any(|w| w == key);
        let plain_lookup = |phrase: &str| {
            let exact = |p: &str| ALIASES.iter().find(|(a, _)| *a == p).copied();
            let spaced = phrase.replace('-', " ");
            for p in [phrase, spaced.as_str()] {
                if let Some(hit) = exact(p) {
                    return Some(hit);
                }
                let singulars = [
                    p.strip_suffix("ies").map(|s| format!("{s}y")),
                    p.strip_suffix("es").map(str::to_string),
                    p.strip_suffix('s').map(str::to_string),
                ];
                if let Some(hit) = singulars.iter().flatten().find_map(|s| exact(s)) {
                    return Some(hit);
                }
            }
            None
        };
        let mut keys: Vec<String> = vec![String::new(), " ".into(), "a b".into()];
        for set in sets {
            for w in set.split_whitespace() {
                for k in [
                    w.to_string(),
                    format!("{w}s"),
                    w[1..].to_string(),
                    w[..w.len() - 1].to_string(),
                ] {
                    keys.push(k);
                }
            }
        }
        for (a, _) in ALIASES {
            for k in [
                a.to_string(),
                format!("{a}s"),
                format!("{a}es"),
                a.replace(' ', "-"),
                format!("{}ies", a.trim_end_matches('y')),
                format!("{a}x"),
            ] {
                keys.push(k);
            }
        }
        for key in &keys {
            for set in sets {
                assert_eq!(has(set, key), plain_has(set, key), "{key:?} in {set:?}");
            }
            assert_eq!(lookup(key), plain_lookup(key), "{key:?}");
        }
    }

    #[test]
    fn brief_examples() {
        let cases: &[(&str, Option<ObjectType>)] = &[
            (
                "The target is a rectangular block with a flat roof near the grey building.",
                Some(Building),
            ),
            ("A black SUV across from Trumpington Library.", Some(Car)),
            (
                "Look for a large red car that is between the white car and the red hatchback.",
                Some(Car),
            ),
            (
                "The small asphalt car park near the grey car.",
                Some(Parking),
            ),
            (
                "Go to the red sedan. It is on the south-west side of the asphalt car park.",
                Some(Car),
            ),
            (
                "Look for a red car that is in the gravel car park.",
                Some(Car),
            ),
            (
                "Fly to the brown house located near Castle Hill Art Gallery.",
                Some(Building),
            ),
            (
                "Bournville Works is the building with a flat roof next to St Edward's Hall.",
                Some(Building),
            ),
            (
                "The target is large and black and sits near Handsworth Masonic Hall.",
                None,
            ),
            (
                "There is a medium-sized car between the silver hatchback and the white car. That is the target.",
                Some(Car),
            ),
            ("Find the open square near the white car.", Some(Ground)),
            (
                "Close to the silver car, there is a medium-sized sedan.",
                Some(Car),
            ),
            (
                "Please inspect the covered parking area near the red building.",
                Some(Parking),
            ),
        ];
        for &(text, want) in cases {
            cue(text, want);
        }
    }

    #[test]
    fn ground_aliases() {
        for text in [
            "the sports pitch",
            "Fly to the playing field west of the school.",
            "the lawn behind the white house",
            "A large grass area next to the grey car.",
            "Find the open ground near the blue van.",
            "the field",
            "The park next to the library.",
            "The green near the church.",
            "Look for a small courtyard inside the college.",
            "the playground next to the school",
            "A football pitch surrounded by trees.",
            "the grassy field north of the school",
            "Go to the garden behind the cottage.",
        ] {
            cue(text, Some(Ground));
        }
    }

    #[test]
    fn parking_aliases() {
        for text in [
            "the car park behind the shopping centre",
            "the car park with red cars",
            "Fly to the gravel parking lot east of the warehouse.",
            "There is a large parking area next to Histon Road Library.",
            "the parking spaces next to the hotel",
            "Navigate to the multi-storey car park.",
            "the parking garage beside the hotel",
            "An open-air car park near the white building.",
            "The grass car park near the field.",
            "Go to the car-park.",
            "Look for the CAR PARKS near the station.",
            "Please fly to the north-west corner of the parking lot.",
            "The entrance of the car park.",
            "The grey building's car park.",
        ] {
            cue(text, Some(Parking));
        }
    }

    #[test]
    fn car_aliases() {
        for text in [
            "the blue pickup truck parked beside the warehouse",
            "a white van in the parking lot next to the church",
            "the red car in the car park",
            "the white truck parked in front of the building",
            "A silver minivan at the end of the row of parked cars.",
            "The bus parked at the bus stop.",
            "Look for a parked car near the park.",
            "It's a red SUV on the corner.",
            "Find the yellow taxi opposite the cinema.",
            "The green car near the lawn.",
            "The target is the grey vehicle north-west of the grass field.",
            "In the gravel car park, there is a red car.",
            "North-west of Trumpington Library, there is a white hatchback.",
            "Next to the church is the red car.",
            "A black Car next to St Chad's Cathedral.",
            "Find the white car. It is parked along the street.",
            "Target: a red car near the library.",
            "Look for an SUV. It's parked beside the warehouse.",
            "Fly to the white car, which is next to the grass.",
            "Fly north past the church. The target is a red car.",
            "Two cars, one white and one red, near the church. That is the target.",
        ] {
            cue(text, Some(Car));
        }
    }

    #[test]
    fn building_aliases() {
        for text in [
            "the tall tower on the corner",
            "The large white office building with a pitched roof west of the car park.",
            "Find the church near the grass field.",
            "the warehouse next to the parking lot",
            "A large L-shaped building next to the white car.",
            "A square building near the open square.",
            "The target is a house with a red roof near the green.",
            "Land on the roof of the tall building near the car park.",
            "This is a large grey building with many windows, located at the corner of two streets.",
            "The target is large and grey. It is a house near the field.",
            "the garage next to the house",
            "The building next to the car park is the target.",
            "The target object is a tall tower.",
            "Go to the row of terraced houses opposite the park.",
        ] {
            cue(text, Some(Building));
        }
    }

    #[test]
    fn no_cue_when_target_names_no_category() {
        for text in [
            "",
            "   ",
            "...!?,;",
            "The target is large and black and sits near Handsworth Masonic Hall.",
            "Look for the large white one near Selly Oak Library.",
            "It is large and white, near the grey building.",
            "Near the red car, look for something large and white.",
            "The target is white and lies in the north part of the map.",
            "The L-shaped one with a pitched roof.",
            "Find the square one next to the car park.",
            "The target is medium-sized and green and sits in the north part of the map.",
            "It is green, across from St Mary's Cathedral.",
            "Not far from St Philip's Chapel, look for something small and green.",
            "Fly to the area near the white house.",
            "That is the target.",
            "这是一辆红色的汽车，在停车场旁边。",
            "Ça c'est la cible près de l'église.",
            "🚗🚗 near the 🏠",
        ] {
            cue(text, None);
        }
    }

    #[test]
    fn odd_text_does_not_panic() {
        for text in [
            "'",
            "-",
            "a-",
            "'s",
            "St.",
            "St. ",
            "with a",
            "with a roof",
            "of of of",
            "the the",
            "2.5.",
            "Ünïcödé Straße near the Café",
            "\u{0130}stanbul car",
            ",,,",
            "and and",
            "Close to the silver car,",
            "there is",
            "It is",
            "It's",
            "near",
            "between and",
        ] {
            let p = parse(text);
            assert!(p.target_words.iter().all(|w| !w.is_empty()), "{text:?}");
        }
        cue("Ünïcödé Straße near the Café", None);
        cue("\u{0130}stanbul car", Some(Car));
    }

    #[test]
    fn target_words_and_alias() {
        let p = parse("The target is a rectangular block with a flat roof near the grey building.");
        assert_eq!(p.target_words, ["rectangular", "block", "flat", "roof"]);
        assert_eq!(p.cue_alias.as_deref(), Some("block"));
        assert_eq!(p.relation.as_deref(), Some("near"));
        assert_eq!(p.landmarks, ["grey building"]);

        let p = parse("The small asphalt car park near the grey car.");
        assert_eq!(p.target_words, ["small", "asphalt", "car", "park"]);
        assert_eq!(p.cue_alias.as_deref(), Some("car park"));
        assert_eq!(p.landmarks, ["grey car"]);

        let p = parse("Look for the CAR PARKS near the station.");
        assert_eq!(p.cue_alias.as_deref(), Some("car park"));

        let p = parse(
            "There is a medium-sized car between the silver hatchback and the white car. That is the target.",
        );
        assert_eq!(p.target_words, ["medium-sized", "car"]);
        assert_eq!(p.relation.as_deref(), Some("between"));
        assert_eq!(p.landmarks, ["silver hatchback", "white car"]);

        let p = parse("The target is large and black and sits near Handsworth Masonic Hall.");
        assert_eq!(p.target_words, ["large", "black"]);
        assert_eq!(p.cue, None);
        assert_eq!(p.cue_alias, None);
        assert_eq!(p.relation.as_deref(), Some("near"));
        assert!(p.landmarks.is_empty());

        let p = parse("A large, white building beside the lawn.");
        assert_eq!(p.target_words, ["large", "white", "building"]);
    }

    #[test]
    fn relations() {
        let rel = |t: &str| parse(t).relation;
        assert_eq!(
            rel("Go to the red sedan. It is on the south-west side of the asphalt car park.")
                .as_deref(),
            Some("south-west")
        );
        assert_eq!(
            rel("A black SUV across from Trumpington Library.").as_deref(),
            Some("across")
        );
        assert_eq!(
            rel("Close to the silver car, there is a medium-sized sedan.").as_deref(),
            Some("close")
        );
        assert_eq!(
            rel("The white truck parked in front of the building.").as_deref(),
            Some("front")
        );
        assert_eq!(
            rel("A red car not far from the church.").as_deref(),
            Some("near")
        );
        assert_eq!(
            rel("A red car west of the church.").as_deref(),
            Some("west")
        );
        assert_eq!(
            rel("Look for a red car that is in the gravel car park.").as_deref(),
            Some("in")
        );
        assert_eq!(rel("The red car."), None);
    }

    #[test]
    fn proper_names() {
        let names = |t: &str| parse(t).proper_names;
        assert_eq!(
            names("A black SUV across from Trumpington Library."),
            ["Trumpington Library"]
        );
        assert_eq!(
            names("Bournville Works is the building with a flat roof next to St Edward's Hall."),
            ["Bournville Works", "St Edward's Hall"]
        );
        assert_eq!(
            names("Fly to the brown house located near Castle Hill Art Gallery."),
            ["Castle Hill Art Gallery"]
        );
        assert_eq!(
            names("North-west of Histon Road Library, there is a white hatchback."),
            ["Histon Road Library"]
        );
        assert_eq!(
            names("A red car between Trumpington Library and Histon Road Library."),
            ["Trumpington Library", "Histon Road Library"]
        );
        assert_eq!(
            names("The car near St. Mary's  Church."),
            ["St. Mary's Church"]
        );
        assert_eq!(names("The red car opposite Tesco."), ["Tesco"]);
        assert_eq!(
            names("Look for the Church of the Holy Cross."),
            ["Church of the Holy Cross"]
        );
        assert!(names("An L-shaped building next to the white SUV.").is_empty());
        assert!(names("The target is large. Find it.").is_empty());
        assert!(names("the red car near trumpington library").is_empty());
    }

    #[test]
    fn landmark_names_do_not_give_the_cue() {
        // A landmark named "Hall"/"Library" is a building, but the target is not.
        let p = parse("The target is small and sits across from Histon Road Library.");
        assert_eq!(p.cue, None);
        assert_eq!(p.proper_names, ["Histon Road Library"]);
        // A named target is described by its own noun after "is the".
        let p = parse("Trumpington Library is the red house next to the car park.");
        assert_eq!(p.cue, Some(Building));
        assert_eq!(p.target_words, ["red", "house"]);
        assert_eq!(p.landmarks, ["car park"]);
    }

    #[test]
    fn alias_table() {
        assert_eq!(alias_category("car park"), Some(Parking));
        assert_eq!(alias_category("Car Parks"), Some(Parking));
        assert_eq!(alias_category("car-park"), Some(Parking));
        assert_eq!(alias_category("car"), Some(Car));
        assert_eq!(alias_category("SUVs"), Some(Car));
        assert_eq!(alias_category("buses"), Some(Car));
        assert_eq!(alias_category("lorries"), Some(Car));
        assert_eq!(alias_category("houses"), Some(Building));
        assert_eq!(alias_category("churches"), Some(Building));
        assert_eq!(alias_category("pitches"), Some(Ground));
        assert_eq!(alias_category("grass"), Some(Ground));
        assert_eq!(alias_category("the building's"), None);
        assert_eq!(alias_category("building's"), Some(Building));
        assert_eq!(alias_category("parking garage"), Some(Parking));
        assert_eq!(alias_category("garage"), Some(Building));
        assert_eq!(alias_category("park"), Some(Ground));
        assert_eq!(alias_category("parked"), None);
        assert_eq!(alias_category("works"), None);
        assert_eq!(alias_category(""), None);
        assert_eq!(alias_category("!!"), None);
        // Every entry is a normalised key of its own lookup.
        for &(alias, ty) in ALIASES {
            assert_eq!(alias, alias.to_lowercase().trim(), "{alias}");
            assert_eq!(alias_category(alias), Some(ty), "{alias}");
        }
        let mut keys: Vec<&str> = ALIASES.iter().map(|a| a.0).collect();
        keys.sort_unstable();
        let n = keys.len();
        keys.dedup();
        assert_eq!(keys.len(), n, "duplicate alias");
    }

    #[test]
    fn generator_category_words_are_all_covered() {
        for w in lguvi_core::synth::text::CATEGORY_WORDS {
            assert!(alias_category(w).is_some(), "{w}");
        }
    }

    /// Parity with the embedded dataset: every description that names a category gets its
    /// object's type, every category-free one gets no cue (the generator's own
    /// `mentions_category` is the reference).
    #[test]
    fn embedded_dataset_parity() {
        use lguvi_core::loader::{LoadOptions, load_dataset};
        use lguvi_core::synth::{SynthConfig, generate, text::mentions_category};
        let src = generate(&SynthConfig {
            seed: 3,
            scale: 0.05,
        })
        .expect("generate");
        let ds = load_dataset(&src, &LoadOptions::default()).expect("load");
        let (mut total, mut plain, mut wrong) = (0, 0, Vec::new());
        for o in ds.scenes.values().flat_map(|s| &s.objects) {
            for d in &o.descriptions {
                total += 1;
                let want = mentions_category(d).then_some(o.object_type);
                plain += usize::from(want.is_none());
                if type_cue(d) != want {
                    wrong.push(format!("{d:?}: want {want:?}"));
                }
            }
        }
        assert!(
            total > 1000 && plain > 100,
            "{total} descriptions, {plain} plain"
        );
        assert!(
            wrong.is_empty(),
            "{} of {total} wrong: {:#?}",
            wrong.len(),
            wrong
        );
    }

    #[test]
    fn generator_templates() {
        // One sentence per template of synth/text.rs, with every target noun.
        let nouns: &[(&str, ObjectType)] = &[
            ("white car", Car),
            ("large vehicle", Car),
            ("small SUV", Car),
            ("red hatchback", Car),
            ("grey building with a flat roof", Building),
            ("L-shaped office building", Building),
            ("tall tower", Building),
            ("covered parking lot", Parking),
            ("gravel car park", Parking),
            ("medium-sized parking area", Parking),
            ("large grass area", Ground),
            ("small open ground", Ground),
            ("paved open square", Ground),
            ("sports pitch", Ground),
            ("playing field", Ground),
        ];
        let relations = [
            "near the grey car",
            "between the white car and Histon Road Library",
            "south-west of the parking lot",
            "at the end of the row of parked cars",
            "in the north-east part of the map",
            "on the east side of the asphalt car park",
            "close to the open square",
        ];
        for &(p, ty) in nouns {
            for r in relations {
                let a = if p.starts_with(['a', 'e', 'i', 'o', 'u', 'L', 'S']) {
                    "an"
                } else {
                    "a"
                };
                let mut c = r.chars();
                let cap_r: String = c
                    .next()
                    .map(|f| f.to_uppercase().chain(c).collect())
                    .unwrap_or_default();
                for text in [
                    format!("The {p} {r}."),
                    format!("{cap_r}, there is {a} {p}."),
                    format!("Find the {p} {r}."),
                    format!("Look for {a} {p} that is {r}."),
                    format!("Fly to the {p} located {r}."),
                    format!("The target is {a} {p} {r}."),
                    format!("Go to the {p}. It is {r}."),
                    format!("Please inspect the {p} {r}."),
                    format!("There is {a} {p} {r}. That is the target."),
                    format!("{} {p} {r}.", if a == "an" { "An" } else { "A" }),
                    format!("Selly Oak Hall is the {p} {r}."),
                    format!("the target is {a} {p} {r} please."),
                    format!("Find  the {p} {r}. It is parked along the street."),
                ] {
                    let parsed = parse(&text);
                    assert_eq!(parsed.cue, Some(ty), "{text:?} -> {parsed:#?}");
                }
            }
        }
    }
}
