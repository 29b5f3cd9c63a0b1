//! [`SharedMap`]: a read-write `MAP_SHARED` mapping of a file, the one place Shoal maps memory
//! (row files, the lockstep gate page, the bench's futex floor).

use std::os::fd::AsFd;

/// A read-write `MAP_SHARED` mapping of the first `len` bytes of a file, unmapped on drop.
pub struct SharedMap {
    ptr: std::ptr::NonNull<u8>,
    len: usize,
}

impl SharedMap {
    /// Maps `len` bytes of the open file `fd` (which may be closed afterwards).
    pub fn new(fd: impl AsFd, len: usize) -> std::io::Result<Self> {
        use rustix::mm::{MapFlags, ProtFlags};
        // SAFETY: a fresh mapping placed by the kernel (null hint); nothing else refers to it.
        let p = unsafe {
            rustix::mm::mmap(
                std::ptr::null_mut(),
                len,
                ProtFlags::READ | ProtFlags::WRITE,
                MapFlags::SHARED,
                fd,
                0,
            )?
        };
        let ptr = std::ptr::NonNull::new(p.cast())
            .ok_or_else(|| std::io::Error::other("mmap returned null"))?;
        Ok(Self { ptr, len })
    }

    /// Maps `len` bytes of file descriptor number `fd`, inherited from the parent process
    /// (its number given on the command line). An `fd` that is not open is an error.
    pub fn of_inherited_fd(fd: i32, len: usize) -> std::io::Result<Self> {
        if fd < 0 {
            return Err(rustix::io::Errno::BADF.into());
        }
        // SAFETY: the descriptor is only borrowed for the `mmap` call below, during which
        // nothing in this process closes it (an inherited descriptor is never closed by
        // Shoal); a number that is not open makes `mmap` fail with EBADF.
        let borrowed = unsafe { std::os::fd::BorrowedFd::borrow_raw(fd) };
        Self::new(borrowed, len)
    }

    /// The 32-bit word at byte `offset` of the mapping, for atomic access shared with the
    /// other processes that map the file (None past the end or off a 4-byte boundary).
    pub fn atomic_u32(&self, offset: usize) -> Option<&std::sync::atomic::AtomicU32> {
        if !offset.is_multiple_of(4) || offset.checked_add(4)? > self.len {
            return None;
        }
        // SAFETY: the word lies within this live mapping (checked above), is aligned (the
        // mapping is page aligned and `offset` a multiple of 4), lives as long as `self`, and
        // every process accesses it atomically only.
        Some(unsafe {
            &*self
                .ptr
                .as_ptr()
                .add(offset)
                .cast::<std::sync::atomic::AtomicU32>()
        })
    }

    /// Start of the mapping (page aligned).
    pub fn as_ptr(&self) -> *mut u8 {
        self.ptr.as_ptr()
    }

    /// Mapped bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for a zero-length mapping (never made: `mmap` refuses it).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Advises the kernel about `[offset, offset + len)` of the mapping (clamped to it). A
    /// hint: an error costs speed only, and is returned for the caller to judge.
    pub fn advise(
        &self,
        offset: usize,
        len: usize,
        advice: rustix::mm::Advice,
    ) -> std::io::Result<()> {
        let offset = offset.min(self.len);
        let len = len.min(self.len - offset);
        // SAFETY: the range lies within this live mapping; advice changes no memory contents
        // (the advice values used here: random access, populate).
        unsafe { rustix::mm::madvise(self.ptr.as_ptr().add(offset).cast(), len, advice)? };
        Ok(())
    }
}

impl Drop for SharedMap {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `new`, not used after this.
        unsafe {
            let _ = rustix::mm::munmap(self.ptr.as_ptr().cast(), self.len);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_mappings_of_one_file_see_each_others_writes_and_the_file_keeps_them() {
        let f = tempfile::tempfile().unwrap();
        f.set_len(8192).unwrap();
        let a = SharedMap::new(&f, 8192).unwrap();
        let b = SharedMap::new(&f, 8192).unwrap();
        assert_eq!(a.as_ptr() as usize % 4096, 0);
        // SAFETY: within both live mappings.
        unsafe {
            a.as_ptr().add(5000).write_volatile(42);
            assert_eq!(b.as_ptr().add(5000).read_volatile(), 42);
        }
        a.advise(0, usize::MAX, rustix::mm::Advice::Random).unwrap();
        let word = a.atomic_u32(128).unwrap();
        word.store(7, std::sync::atomic::Ordering::SeqCst);
        assert_eq!(
            b.atomic_u32(128)
                .unwrap()
                .load(std::sync::atomic::Ordering::SeqCst),
            7
        );
        assert!(
            a.atomic_u32(8190).is_none()
                && a.atomic_u32(8192).is_none()
                && a.atomic_u32(2).is_none()
        );
        drop((a, b));
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut &f, &mut bytes).unwrap();
        assert_eq!(bytes[5000], 42);
    }
}
