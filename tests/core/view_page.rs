//! The self-contained 3D page as text: nothing in a scene can end a script element early.

use bodyschema::view::View;

/// The text of the page's `<script id="scene">` element.
fn scene_element(page: &str) -> &str {
    let scene = page.split("id=\"scene\">").nth(1).expect("a scene element");
    &scene[..scene.find("</script>").expect("the scene element ends")]
}

#[test]
fn nothing_in_the_scene_can_close_its_script_element() {
    let mut v = View::new("a <b> & \"c\" </script><!--");
    v.note("</script><script>alert(1)</script>");
    let page = v.to_html().unwrap();
    assert!(page.contains("<title>a &lt;b&gt; &amp; &quot;c&quot; &lt;/script&gt;&lt;!--</title>"));
    let scene = scene_element(&page);
    assert!(!scene.contains('<'), "{scene}");
    let json: serde_json::Value = serde_json::from_str(scene).unwrap();
    assert_eq!(json["title"], "a <b> & \"c\" </script><!--");
    assert_eq!(json["notes"][0], "</script><script>alert(1)</script>");
}

#[test]
fn the_page_has_its_three_scripts_and_no_other_end_of_script() {
    // The scene, three.js and the viewer: a `</script` inside the vendored code would end its
    // element early and break the page.
    let page = View::new("empty").to_html().unwrap();
    assert_eq!(page.matches("<script").count(), 3);
    assert_eq!(page.matches("</script").count(), 3);
}
