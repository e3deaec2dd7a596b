//! [`Pooled`]: iceoryx2's single-threaded Arc sync policy (`SingleThreaded`,
//! an `Rc`) with its blocks recycled, so the per-sample path allocates
//! nothing once warm.
//!
//! iceoryx2 0.10.0 wraps every loaned sample's state in a fresh
//! `Service::ArcThreadSafetyPolicy` (`ChunkMutSharedState::new` in
//! `Publisher::loan_uninit`), which for `ipc::Service` is one `Rc` per
//! sample. A [`Pooled`] is the same reference-counted pointer (count + value
//! in one block, neither `Send` nor `Sync`), but a block whose last pointer
//! goes is pushed onto a thread-local intrusive free list of its `Layout`
//! instead of being freed, and the next `new` of that layout pops it. No
//! lock: the lists are per thread. A small fixed table of layouts
//! ([`LAYOUTS`], claimed on first free) with at most [`MAX_FREE`] blocks each;
//! beyond that, or once the thread's pool is gone (thread exit), blocks come
//! from and go back to the global allocator. Every block, pooled or not, is a
//! global-allocator allocation of its exact layout, so any block may end in
//! any list or in `dealloc`.

use core::alloc::Layout;
use core::cell::Cell;
use core::fmt::{self, Debug};
use core::marker::PhantomData;
use core::ops::Deref;
use core::ptr::{self, NonNull};

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};

/// Distinct block layouts recycled per thread. One serves every publisher's
/// loans (their state has one layout whatever the payload); the rest covers
/// ports and other iceoryx2 states that are created and dropped at setup.
pub const LAYOUTS: usize = 16;
/// Free blocks kept per layout (a burst of loans beyond this is freed).
pub const MAX_FREE: usize = 64;

/// What one allocation holds: the count, then the value.
#[repr(C)]
struct Block<T> {
    refs: Cell<usize>,
    value: T,
}

/// A free block's first word: the next free block of the same layout.
struct FreeBlock {
    next: *mut FreeBlock,
}

// A free block is overlaid on a `Block<T>`, which starts with a usize and so
// is at least as large and as aligned as a `FreeBlock`.
const _: () = assert!(size_of::<FreeBlock>() <= size_of::<usize>());
const _: () = assert!(align_of::<FreeBlock>() <= align_of::<usize>());

/// One free list; `layout == None` marks an unclaimed entry.
struct Slot {
    layout: Cell<Option<Layout>>,
    head: Cell<*mut FreeBlock>,
    free: Cell<usize>,
}

struct Pool {
    slots: [Slot; LAYOUTS],
}

impl Pool {
    const fn new() -> Self {
        Self {
            slots: [const {
                Slot {
                    layout: Cell::new(None),
                    head: Cell::new(ptr::null_mut()),
                    free: Cell::new(0),
                }
            }; LAYOUTS],
        }
    }

    fn slot(&self, layout: Layout) -> Option<&Slot> {
        self.slots.iter().find(|s| s.layout.get() == Some(layout))
    }

    /// A free block of `layout`, if one is cached.
    fn pop(&self, layout: Layout) -> Option<NonNull<u8>> {
        let slot = self.slot(layout)?;
        let head = NonNull::new(slot.head.get())?;
        // SAFETY: `head` is a block of this list: not referenced by anyone
        // else, its first word written by `push` as a `FreeBlock`.
        slot.head.set(unsafe { head.as_ptr().read().next });
        slot.free.set(slot.free.get() - 1);
        Some(head.cast())
    }

    /// Caches `block` (of `layout`); false when its list is full or no
    /// entry is left for a new layout (then the caller frees it).
    fn push(&self, block: NonNull<u8>, layout: Layout) -> bool {
        let slot = match self.slot(layout) {
            Some(s) => s,
            None => match self.slots.iter().find(|s| s.layout.get().is_none()) {
                Some(s) => {
                    s.layout.set(Some(layout));
                    s
                }
                None => return false,
            },
        };
        if slot.free.get() >= MAX_FREE {
            return false;
        }
        let node = block.cast::<FreeBlock>();
        // SAFETY: `block` is an unreferenced allocation of a `Block<T>`
        // layout, large and aligned enough for a `FreeBlock` (asserted above).
        unsafe {
            node.as_ptr().write(FreeBlock {
                next: slot.head.get(),
            })
        };
        slot.head.set(node.as_ptr());
        slot.free.set(slot.free.get() + 1);
        true
    }

    /// Free blocks cached for `layout` (tests).
    #[cfg(test)]
    fn cached(&self, layout: Layout) -> usize {
        self.slot(layout).map_or(0, |s| s.free.get())
    }

    #[cfg(test)]
    fn claimed(&self) -> usize {
        self.slots
            .iter()
            .filter(|s| s.layout.get().is_some())
            .count()
    }
}

impl Drop for Pool {
    /// Thread exit: every cached block goes back to the global allocator.
    fn drop(&mut self) {
        for s in &self.slots {
            let Some(layout) = s.layout.get() else {
                continue;
            };
            while let Some(b) = self.pop(layout) {
                // SAFETY: every cached block was allocated by the global
                // allocator with exactly this layout and is unreferenced.
                unsafe { std::alloc::dealloc(b.as_ptr(), layout) };
            }
        }
    }
}

thread_local! {
    static POOL: Pool = const { Pool::new() };
}

fn alloc_block(layout: Layout) -> Option<NonNull<u8>> {
    // after the thread's pool is destroyed: straight to the allocator
    if let Some(b) = POOL.try_with(|p| p.pop(layout)).ok().flatten() {
        return Some(b);
    }
    // SAFETY: `layout` is a `Block<T>`'s, never zero-sized (it holds a usize).
    NonNull::new(unsafe { std::alloc::alloc(layout) })
}

fn free_block(block: NonNull<u8>, layout: Layout) {
    if !POOL.try_with(|p| p.push(block, layout)).unwrap_or(false) {
        // SAFETY: `block` was allocated by the global allocator with
        // `layout` (by `alloc_block`) and nothing references it any more.
        unsafe { std::alloc::dealloc(block.as_ptr(), layout) };
    }
}

/// An `Rc<T>` whose block is recycled through a per-thread pool; used as
/// iceoryx2's `ArcThreadSafetyPolicy` by [`super::service::Service`].
/// Neither `Send` nor `Sync`, like iceoryx2's `SingleThreaded`.
pub struct Pooled<T> {
    block: NonNull<Block<T>>,
    // owns a T (drop check), and is !Send + !Sync like Rc
    _owns: PhantomData<Block<T>>,
    _local: PhantomData<*const ()>,
}

impl<T> Pooled<T> {
    /// Moves `value` into a block (recycled when one is cached); `None`
    /// only when the global allocator fails.
    pub fn try_new(value: T) -> Option<Self> {
        let block = alloc_block(Layout::new::<Block<T>>())?.cast::<Block<T>>();
        // SAFETY: `block` is an unreferenced allocation of Block<T>'s layout,
        // so valid and aligned for writing one Block<T>.
        unsafe {
            block.as_ptr().write(Block {
                refs: Cell::new(1),
                value,
            })
        };
        Some(Self {
            block,
            _owns: PhantomData,
            _local: PhantomData,
        })
    }

    fn inner(&self) -> &Block<T> {
        // SAFETY: the block lives (initialised, not freed) while any pointer
        // to it exists: `self` holds one of the counted references.
        unsafe { self.block.as_ref() }
    }

    /// Pointers to this value.
    fn count(&self) -> usize {
        self.inner().refs.get()
    }
}

impl<T> Deref for Pooled<T> {
    type Target = T;

    fn deref(&self) -> &T {
        &self.inner().value
    }
}

impl<T> Clone for Pooled<T> {
    fn clone(&self) -> Self {
        let refs = &self.inner().refs;
        // as Rc: a count overflow (only reachable by leaking) aborts
        refs.set(
            refs.get()
                .checked_add(1)
                .unwrap_or_else(|| std::process::abort()),
        );
        Self {
            block: self.block,
            _owns: PhantomData,
            _local: PhantomData,
        }
    }
}

impl<T> Drop for Pooled<T> {
    fn drop(&mut self) {
        let refs = &self.inner().refs;
        let n = refs.get() - 1;
        refs.set(n);
        if n == 0 {
            // SAFETY: this was the last pointer: the value is dropped exactly
            // once, here, and nothing can reach the block afterwards.
            unsafe { ptr::drop_in_place(&raw mut (*self.block.as_ptr()).value) };
            free_block(self.block.cast(), Layout::new::<Block<T>>());
        }
    }
}

impl<T: Debug> Debug for Pooled<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Pooled")
            .field("data", &self.inner().value)
            .finish()
    }
}

impl<T: Abandonable> Abandonable for Pooled<T> {
    /// As iceoryx2's `SingleThreaded`: the sole owner abandons the value in
    /// place (not dropped, its block leaked); a shared one only lets go of
    /// its reference.
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // SAFETY: the caller guarantees `this` points to a valid, not yet
        // dropped Pooled (and does not use it afterwards).
        let this_ref = unsafe { this.as_ref() };
        let block = this_ref.block;
        if this_ref.count() == 1 {
            // SAFETY: the only pointer to the block, so nothing else
            // accesses the value; it is initialised and non-null.
            unsafe {
                T::abandon_in_place(NonNull::new_unchecked(&raw mut (*block.as_ptr()).value))
            };
        } else {
            // SAFETY: valid and not dropped before (caller), and the caller
            // forgets it afterwards: this is its one drop, releasing a
            // reference that is not the last.
            unsafe { ptr::drop_in_place(this.as_ptr()) };
        }
    }
}

/// The guard of `Pooled`'s `ArcSyncPolicy::lock`: a clone, as in `SingleThreaded`.
pub struct PooledGuard<'parent, T> {
    data: Pooled<T>,
    _lifetime: PhantomData<&'parent ()>,
}

impl<T> Deref for PooledGuard<'_, T> {
    type Target = T;

    fn deref(&self) -> &T {
        &self.data
    }
}

impl<'parent, T: Send + Debug + Abandonable> LockGuard<'parent, T> for PooledGuard<'parent, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for Pooled<T> {
    type LockGuard<'parent>
        = PooledGuard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        Pooled::try_new(value).ok_or(ArcSyncPolicyCreationError::InsufficientResources)
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        PooledGuard {
            data: self.clone(),
            _lifetime: PhantomData,
        }
    }
}

#[cfg(test)]
pub(super) mod tests;
