//! Readers of public datasets' own layouts (for `rsu import`): frames, sensor poses and ground
//! truth in the site frame. Writing bags is the CLI's part; this module never sees ROS types.

pub mod tumtraf;
