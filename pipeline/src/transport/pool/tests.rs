use super::*;

use std::rc::Rc;

/// Counts its drops and abandons in shared cells.
#[derive(Debug)]
struct Probe {
    drops: Rc<Cell<u32>>,
    abandons: Rc<Cell<u32>>,
    payload: u64,
}

impl Drop for Probe {
    fn drop(&mut self) {
        self.drops.set(self.drops.get() + 1);
    }
}

impl Abandonable for Probe {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // SAFETY: the caller passes a valid Probe.
        let p = unsafe { this.as_ref() };
        p.abandons.set(p.abandons.get() + 1);
    }
}

fn probe(payload: u64) -> (Probe, Rc<Cell<u32>>, Rc<Cell<u32>>) {
    let drops = Rc::new(Cell::new(0));
    let abandons = Rc::new(Cell::new(0));
    (
        Probe {
            drops: drops.clone(),
            abandons: abandons.clone(),
            payload,
        },
        drops,
        abandons,
    )
}

/// A plain value for the ArcSyncPolicy API (which wants Send + Abandonable).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Num(u64);

impl Abandonable for Num {
    unsafe fn abandon_in_place(_: NonNull<Self>) {}
}

fn layout_of<T>() -> Layout {
    Layout::new::<Block<T>>()
}

fn cached<T>() -> usize {
    POOL.with(|p| p.cached(layout_of::<T>()))
}

#[test]
fn value_is_dropped_exactly_once_when_the_last_pointer_goes() {
    let (v, drops, _) = probe(7);
    let a = Pooled::try_new(v).unwrap();
    let b = a.clone();
    let c = b.clone();
    assert_eq!(a.count(), 3);
    assert_eq!(c.payload, 7);
    drop(a);
    drop(c);
    assert_eq!(drops.get(), 0, "dropped while a clone lives");
    assert_eq!(b.payload, 7);
    drop(b);
    assert_eq!(drops.get(), 1);
}

#[test]
fn a_lock_guard_keeps_the_value_alive_and_counts_as_a_pointer() {
    let a = <Pooled<Num> as ArcSyncPolicy<Num>>::new(Num(41)).unwrap();
    let g = a.lock();
    assert_eq!(*g, Num(41));
    assert_eq!(a.count(), 2);
    let g2 = a.lock();
    assert_eq!(g2.0 + g.0, 82);
    assert_eq!(a.count(), 3);
    drop(g);
    assert_eq!(a.count(), 2);
    drop(g2);
    assert_eq!(a.count(), 1);
}

#[test]
fn blocks_are_reused_after_warm_up() {
    #[derive(Debug)]
    struct Big([u64; 9]);
    let first = Pooled::try_new(Big([1; 9])).unwrap();
    let addr = first.block.as_ptr() as usize;
    assert_eq!(cached::<Big>(), 0);
    drop(first);
    assert_eq!(cached::<Big>(), 1);
    for i in 0..100u64 {
        let p = Pooled::try_new(Big([i; 9])).unwrap();
        assert_eq!(p.block.as_ptr() as usize, addr, "block not recycled");
        assert_eq!(cached::<Big>(), 0);
        assert_eq!(p.0[8], i);
    }
    assert_eq!(cached::<Big>(), 1);
    // two alive at once: one from the list, one new; both cached after
    let a = Pooled::try_new(Big([2; 9])).unwrap();
    let b = Pooled::try_new(Big([3; 9])).unwrap();
    assert_eq!(a.block.as_ptr() as usize, addr);
    assert_ne!(b.block.as_ptr() as usize, addr);
    drop((a, b));
    assert_eq!(cached::<Big>(), 2);
}

#[test]
fn several_layouts_have_separate_lists() {
    #[derive(Debug)]
    #[repr(align(64))]
    struct Aligned(u8);
    let a = Pooled::try_new(1u8).unwrap();
    let b = Pooled::try_new([0u64; 5]).unwrap();
    let c = Pooled::try_new(Aligned(3)).unwrap();
    let (pa, pb, pc) = (
        a.block.as_ptr() as usize,
        b.block.as_ptr() as usize,
        c.block.as_ptr() as usize,
    );
    assert_eq!(pc % 64, 0);
    drop((a, b, c));
    assert_eq!(cached::<u8>(), 1);
    assert_eq!(cached::<[u64; 5]>(), 1);
    assert_eq!(cached::<Aligned>(), 1);
    // each layout gets its own block back, correctly aligned
    let c = Pooled::try_new(Aligned(9)).unwrap();
    let b = Pooled::try_new([7u64; 5]).unwrap();
    let a = Pooled::try_new(2u8).unwrap();
    assert_eq!(c.block.as_ptr() as usize, pc);
    assert_eq!(b.block.as_ptr() as usize, pb);
    assert_eq!(a.block.as_ptr() as usize, pa);
    assert_eq!((*a, b[4], c.0), (2, 7, 9));
}

#[test]
fn a_full_table_falls_back_to_the_global_allocator() {
    /// Distinct sizes: one layout per N.
    #[derive(Debug)]
    struct Bytes<const N: usize>([u8; N]);
    macro_rules! fill {
        ($($n:literal)*) => {$(
            drop(Pooled::try_new(Bytes([$n as u8; $n])).unwrap());
            assert_eq!(cached::<Bytes<$n>>(), 1);
        )*};
    }
    // 16 layouts (sizes 16, 24, …, 136) claim the whole table
    fill!(8 16 24 32 40 48 56 64 72 80 88 96 104 112 120 128);
    assert_eq!(POOL.with(|p| p.claimed()), LAYOUTS);
    // a 17th is allocated and freed without the pool, and works
    let x = Pooled::try_new(Bytes([5u8; 200])).unwrap();
    let y = x.clone();
    assert_eq!(y.0[199], 5);
    drop((x, y));
    assert_eq!(cached::<Bytes<200>>(), 0);
    assert_eq!(POOL.with(|p| p.claimed()), LAYOUTS);
    // a claimed layout still recycles
    let again = Pooled::try_new(Bytes([1u8; 8])).unwrap();
    assert_eq!(cached::<Bytes<8>>(), 0);
    drop(again);
    assert_eq!(cached::<Bytes<8>>(), 1);
}

#[test]
fn a_list_keeps_at_most_max_free_blocks() {
    let many: Vec<_> = (0..MAX_FREE as u32 + 10)
        .map(|i| Pooled::try_new(i).unwrap())
        .collect();
    drop(many);
    assert_eq!(cached::<u32>(), MAX_FREE);
}

#[test]
fn abandoning_the_sole_owner_abandons_the_value_and_does_not_drop_it() {
    let (v, drops, abandons) = probe(1);
    let p = Pooled::try_new(v).unwrap();
    p.abandon();
    assert_eq!((abandons.get(), drops.get()), (1, 0));
    // the block is leaked, as SingleThreaded leaks its Rc: not recycled
    assert_eq!(cached::<Probe>(), 0);
}

#[test]
fn abandoning_a_shared_pointer_only_releases_it() {
    let (v, drops, abandons) = probe(2);
    let p = Pooled::try_new(v).unwrap();
    let q = p.clone();
    q.abandon();
    assert_eq!((abandons.get(), drops.get()), (0, 0));
    assert_eq!(p.count(), 1);
    assert_eq!(p.payload, 2);
    drop(p);
    assert_eq!((abandons.get(), drops.get()), (0, 1));
    assert_eq!(cached::<Probe>(), 1);
}

#[test]
fn each_thread_has_its_own_pool() {
    // (the spawned thread's cached block is freed by its pool's destructor)
    std::thread::spawn(|| {
        drop(Pooled::try_new(3u16).unwrap());
        assert_eq!(cached::<u16>(), 1);
    })
    .join()
    .unwrap();
    assert_eq!(cached::<u16>(), 0);
}

#[test]
fn debug_shows_the_value() {
    let p = Pooled::try_new(12u8).unwrap();
    assert_eq!(format!("{p:?}"), "Pooled { data: 12 }");
}

/// Autoref specialisation: `(&&SendProbe::<T>(PhantomData)).is_send()` is
/// true only for Send types (both traits in scope).
pub(crate) struct SendProbe<T>(pub(crate) PhantomData<T>);
pub(crate) trait ViaSend {
    fn is_send(&self) -> bool {
        true
    }
}
impl<T: Send> ViaSend for &SendProbe<T> {}
pub(crate) trait ViaAny {
    fn is_send(&self) -> bool {
        false
    }
}
impl<T> ViaAny for SendProbe<T> {}

#[test]
// the `&&` selects the method (autoref specialisation); clippy's
// suggestion to drop it would make every probe answer false
#[allow(clippy::needless_borrow)]
fn neither_send_nor_sync_like_iceoryx2s_single_threaded() {
    use iceoryx2_cal::arc_sync_policy::single_threaded::SingleThreaded;
    assert!((&&SendProbe::<u64>(PhantomData)).is_send());
    assert!(!(&&SendProbe::<SingleThreaded<Num>>(PhantomData)).is_send());
    assert!(!(&&SendProbe::<Pooled<u64>>(PhantomData)).is_send());
    // !Sync: &Pooled is not Send
    assert!(!(&&SendProbe::<&'static Pooled<u64>>(PhantomData)).is_send());
}
