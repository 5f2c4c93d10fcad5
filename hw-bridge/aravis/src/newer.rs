//! The libaravis calls newer than the 0.8.20 this crate builds against (Ubuntu 22.04's, the
//! Jetson's JetPack 6), looked up in the loaded library: present from 0.8.25 on (Debian 12 has
//! 0.8.26), absent before. Without them a buffer's image is its data from the start, with no row
//! padding, which is what a plain image payload is; a multipart payload needs 0.8.25.

use std::ffi::{c_int, CStr};
use std::sync::OnceLock;

use aravis_sys::ArvBuffer;

type ImageData = unsafe extern "C" fn(*mut ArvBuffer, *mut usize) -> *mut u8;
type ImagePadding = unsafe extern "C" fn(*mut ArvBuffer, *mut c_int, *mut c_int);

#[derive(Clone, Copy)]
pub(crate) struct Newer {
    pub(crate) image_data: Option<ImageData>,
    pub(crate) image_padding: Option<ImagePadding>,
}

/// The library's version, as it reports it (its version getters are newer than 0.8.20 too).
pub(crate) fn library_version() -> String {
    type Getter = unsafe extern "C" fn() -> u32;
    let part = |name: &CStr| {
        let getter = symbol(name);
        // SAFETY: when present, this is libaravis's `guint arv_get_*_version (void)`.
        (!getter.is_null())
            .then(|| unsafe { std::mem::transmute::<*mut libc::c_void, Getter>(getter)() })
    };
    match (
        part(c"arv_get_major_version"),
        part(c"arv_get_minor_version"),
        part(c"arv_get_micro_version"),
    ) {
        (Some(major), Some(minor), Some(micro)) => format!("{major}.{minor}.{micro}"),
        _ => "older than 0.8.23 (no version getters)".to_owned(),
    }
}

/// libaravis itself, found from a function of it this crate calls anyway (so it is loaded).
fn library() -> usize {
    static HANDLE: OnceLock<usize> = OnceLock::new();
    *HANDLE.get_or_init(|| {
        let anchor = aravis_sys::arv_buffer_get_data as *const libc::c_void;
        // SAFETY: dladdr fills `info` for an address inside a loaded object; dlopen with
        // RTLD_NOLOAD only returns a handle to an object already loaded, never loads one.
        unsafe {
            let mut info: libc::Dl_info = std::mem::zeroed();
            if libc::dladdr(anchor, &mut info) == 0 || info.dli_fname.is_null() {
                return 0;
            }
            libc::dlopen(info.dli_fname, libc::RTLD_NOW | libc::RTLD_NOLOAD) as usize
        }
    })
}

fn symbol(name: &CStr) -> *mut libc::c_void {
    let handle = library();
    if handle == 0 {
        return std::ptr::null_mut();
    }
    // SAFETY: dlsym on the handle of the loaded libaravis; a missing symbol gives null.
    unsafe { libc::dlsym(handle as *mut libc::c_void, name.as_ptr()) }
}

pub(crate) fn newer() -> Newer {
    static NEWER: OnceLock<Newer> = OnceLock::new();
    *NEWER.get_or_init(|| {
        let image_data = symbol(c"arv_buffer_get_image_data");
        let image_padding = symbol(c"arv_buffer_get_image_padding");
        // SAFETY: each pointer, when not null, is that libaravis function, whose C signature the
        // type spells (aravis-sys's declarations of the same functions).
        unsafe {
            Newer {
                image_data: (!image_data.is_null())
                    .then(|| std::mem::transmute::<*mut libc::c_void, ImageData>(image_data)),
                image_padding: (!image_padding.is_null())
                    .then(|| std::mem::transmute::<*mut libc::c_void, ImagePadding>(image_padding)),
            }
        }
    })
}

/// Without 0.8.25's image accessor: the image is the first `height` rows of the buffer's data.
pub(crate) fn image_from_data(data: &[u8], height: usize, row_bytes: usize) -> Option<&[u8]> {
    data.get(..height.checked_mul(row_bytes)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_image_is_the_data_s_first_rows_when_there_is_enough() {
        let data: Vec<u8> = (0..100).collect();
        assert_eq!(image_from_data(&data, 4, 20), Some(&data[..80]));
        assert_eq!(
            image_from_data(&data, 6, 20),
            None,
            "a short buffer is no image"
        );
        assert_eq!(image_from_data(&data, usize::MAX, 2), None);
    }

    #[test]
    fn this_machine_s_libaravis_is_found_with_its_newer_calls() {
        let version = library_version();
        let minor_micro: Vec<u32> = version
            .split('.')
            .map(|p| p.parse().expect("number"))
            .collect();
        let newer = newer();
        // The calls are there exactly from the versions that introduced them.
        assert_eq!(
            newer.image_data.is_some(),
            minor_micro[1..] >= [8, 25][..],
            "{version}"
        );
        assert_eq!(
            newer.image_padding.is_some(),
            minor_micro[1..] >= [8, 23][..],
            "{version}"
        );
    }
}
