// Starts Swagger UI on /docs (vendored under static/vendor/swagger-ui, see its SOURCE.md).
window.addEventListener("load", function () {
  window.ui = window.SwaggerUIBundle({
    url: "/openapi.json",
    dom_id: "#swagger-ui",
    deepLinking: true,
  });
});
