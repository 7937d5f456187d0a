// Counts the images that loaded, for people (the footer) and for browser tests (the DOM).
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.dataset.imagesTotal = String(imgs.length);
  document.body.dataset.imagesLoaded = String(ok);
  var out = document.getElementById("images-loaded");
  if (out) { out.textContent = ok + " of " + imgs.length + " images loaded"; }
});
