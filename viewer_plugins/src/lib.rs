//! The hpano viewer's plugins: each module turns a `Frame` into drawables and paints them.
//! Plugins never read files; the app hands them decoded frames. (The views themselves land with issue 6.)
