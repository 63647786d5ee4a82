function m = kb_project_dirs(theta, phi, p)
  % KB_PROJECT_DIRS  Forward model m = P_c(theta, phi), Eqs. (6)-(12) of Kannala & Brandt 2006.
  %   theta, phi: column vectors (rad); p: toolbox-layout vector. Returns N x 2 pixels
  %   (toolbox origin). Written independently of kbref's Python code, to be checked against it.
  q = kb_unpack(p);
  theta = theta(:); phi = phi(:);
  r = q.k(1)*theta + q.k(2)*theta.^3 + q.k(3)*theta.^5 + q.k(4)*theta.^7 + q.k(5)*theta.^9;
  F = @(a) a(1)*cos(phi) + a(2)*sin(phi) + a(3)*cos(2*phi) + a(4)*sin(2*phi);
  dr = (q.l(1)*theta + q.l(2)*theta.^3 + q.l(3)*theta.^5) .* F(q.i);
  dt = (q.m(1)*theta + q.m(2)*theta.^3 + q.m(3)*theta.^5) .* F(q.j);
  xd = (r + dr).*cos(phi) - dt.*sin(phi);
  yd = (r + dr).*sin(phi) + dt.*cos(phi);
  m = [q.mu*xd + q.u0, q.mv*yd + q.v0];
end
